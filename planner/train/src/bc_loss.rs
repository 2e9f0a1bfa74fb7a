//! The behaviour-cloning losses over the prior's Gaussian head and their gradients.
//!
//! A network output row is `[m (act_dim), raw_log_std (act_dim)]`; the prior the
//! planner uses is `mu_pi = tanh(m)`, `Sigma_pi = ((1 - mu_pi^2) s)^2 + var_floor`
//! with `s = exp(log_std(raw))` (`pgcem_worker::policy::gaussian::squashed_moments`).
//!
//! * [`BcLoss::Mse`]: `mean (tanh(m) - y)^2`, the mean head alone; the log-std head
//!   keeps its constant initial value (its gradient is zero).
//! * [`BcLoss::LogStdNll`]: the same NLL, but only the log-std head's own weights
//!   (the last layer's log-std columns and bias) learn; the mean and the shared
//!   hidden layers keep their values bit for bit. Started from a trained prior
//!   (`BcConfig::init`), it gives that prior a state-dependent Sigma_pi(x) without
//!   changing its actions.
//! * [`BcLoss::GaussianNll`] (heteroscedastic cloning): the negative log-likelihood of
//!   the expert's label `y` under `N(mu_pi(x), Sigma_pi(x))`, per action dimension
//!   `0.5 ((y - mu)^2 / Sigma + ln Sigma)` (constant dropped), fitted jointly in both
//!   heads: the prior becomes confident (small Sigma_pi) where the expert's labels are
//!   predictable from the state and uncertain where they are not, which is what
//!   Eq. (12)'s `Sigma_pi^-1` weighting means.
//!
//! [`loss_and_grad`] averages over all `B x act_dim` elements; chunks of rows run in
//! parallel and are summed in a fixed order.

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use pgcem_worker::policy::gaussian::HeadConfig;
use pgcem_worker::policy::mlp::{Mlp, Workspace};

use crate::backprop::{sum_parts, Backprop};

/// Which loss [`loss_and_grad`] fits.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum BcLoss {
    /// Squared error of the squashed mean; constant log-std.
    #[default]
    Mse,
    /// Gaussian negative log-likelihood of Sigma_pi(x): mean and log-std heads jointly.
    GaussianNll,
    /// The same NLL fitted by the log-std head's own weights alone.
    LogStdNll,
}

/// Rows per parallel gradient chunk (fixed, so results do not depend on the thread count).
const CHUNK: usize = 128;

/// Squared error of one element: `(tanh(m) - y)^2` and `dL/dm`.
fn mse_element(m: f32, y: f32) -> (f64, f32) {
    let t = m.tanh();
    let e = t - y;
    ((e * e) as f64, 2.0 * e * (1.0 - t * t))
}

/// Gaussian NLL of one element: `0.5 ((y - mu)^2 / v + ln v)` with `mu = tanh(m)`,
/// `v = ((1 - mu^2) s)^2 + floor`, `s = exp(log_std(raw))`, and `(dL/dm, dL/draw)`:
///
/// `dL/dmu = -(y - mu) / v`, `dL/dv = 0.5 (1/v - (y - mu)^2 / v^2)`,
/// `dv/dmu = -4 mu (1 - mu^2) s^2`, `dmu/dm = 1 - mu^2`,
/// `dv/dlog_std = 2 ((1 - mu^2) s)^2`, `dlog_std/draw` = [`HeadConfig::log_std_grad`].
pub fn nll_element(head: &HeadConfig, m: f32, raw: f32, y: f32) -> (f64, f32, f32) {
    let (m, y) = (m as f64, y as f64);
    let mu = m.tanh();
    let g = 1.0 - mu * mu;
    let s = (head.log_std(raw) as f64).exp();
    let gs2 = (g * s) * (g * s);
    let v = gs2 + head.var_floor as f64;
    let e = y - mu;
    let loss = 0.5 * (e * e / v + v.ln());
    let dl_dv = 0.5 * (1.0 / v - e * e / (v * v));
    let dl_dmu = -e / v + dl_dv * (-4.0 * mu * g * s * s);
    let dl_dm = dl_dmu * g;
    let dl_draw = dl_dv * 2.0 * gs2 * head.log_std_grad(raw) as f64;
    (loss, dl_dm as f32, dl_draw as f32)
}

/// `loss` of the batch `x` (`B x in_dim`, normalised inputs) against the labels `y`
/// (`B x A`, `A` = `head.act_dim`), averaged over its `B x A` elements, and its
/// gradient with respect to the parameters.
pub fn loss_and_grad(mlp: &Mlp, loss: BcLoss, head: &HeadConfig, x: &[f32], y: &[f32]) -> (f64, Vec<f32>) {
    let act = head.act_dim;
    let b = y.len() / act;
    let scale = 1.0 / (b * act) as f32;
    let a2 = 2 * act;
    let parts: Vec<(f64, Vec<f32>)> = x
        .par_chunks(CHUNK * mlp.in_dim())
        .zip(y.par_chunks(CHUNK * act))
        .map_init(
            || (Workspace::new(), Backprop::new()),
            |(ws, bp), (xc, yc)| {
                let rows = yc.len() / act;
                let out = mlp.forward(xc, rows, ws);
                let mut g_out = vec![0.0f32; rows * a2];
                let mut total = 0.0f64;
                for r in 0..rows {
                    for k in 0..act {
                        let (m, raw, label) = (out[r * a2 + k], out[r * a2 + act + k], yc[r * act + k]);
                        let (l, dm, draw) = match loss {
                            BcLoss::Mse => {
                                let (l, dm) = mse_element(m, label);
                                (l, dm, 0.0)
                            }
                            BcLoss::GaussianNll => nll_element(head, m, raw, label),
                            BcLoss::LogStdNll => {
                                let (l, _, draw) = nll_element(head, m, raw, label);
                                (l, 0.0, draw)
                            }
                        };
                        total += l;
                        g_out[r * a2 + k] = dm * scale;
                        g_out[r * a2 + act + k] = draw * scale;
                    }
                }
                let mut grad = vec![0.0f32; mlp.num_params()];
                bp.backward(mlp, ws, rows, &g_out, &mut grad);
                (total, grad)
            },
        )
        .collect();
    let (total, mut grad) = sum_parts(parts, mlp.num_params());
    if loss == BcLoss::LogStdNll {
        keep_log_std_head_only(mlp, act, &mut grad);
    }
    (total * scale as f64, grad)
}

/// Zeroes every gradient entry but the last layer's log-std outputs' (kernel
/// columns `act..2 act` and their biases), so Adam moves nothing else.
fn keep_log_std_head_only(mlp: &Mlp, act: usize, grad: &mut [f32]) {
    let last = mlp.num_layers() - 1;
    let (n_in, n_out) = mlp.layer_dims(last);
    let (kr, br) = (mlp.kernel_range(last), mlp.bias_range(last));
    let mut keep = vec![false; grad.len()];
    for k in 0..n_in {
        keep[kr.start + k * n_out + act..kr.start + (k + 1) * n_out].fill(true);
    }
    keep[br.start + act..br.end].fill(true);
    grad.iter_mut().zip(keep).filter(|(_, k)| !k).for_each(|(g, _)| *g = 0.0);
}

#[cfg(test)]
mod tests {
    use super::*;
    use pgcem_worker::policy::gaussian::{GaussianPolicy, ObsNormaliser};
    use pgcem_worker::policy::Prior;
    use pgcem_worker::task::push::ACTION_DIM;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    const IN: usize = 6;

    fn setup(seed: u64) -> (Mlp, Vec<f32>, Vec<f32>, usize) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut mlp = Mlp::init(&[IN, 8, 2 * ACTION_DIM], 1.0, &mut rng).unwrap();
        for p in mlp.params_mut() {
            *p += rng.random_range(-0.2f32..0.2);
        }
        let b = 5;
        let x: Vec<f32> = (0..b * IN).map(|_| rng.random_range(-1.0f32..1.0)).collect();
        let y: Vec<f32> = (0..b * ACTION_DIM).map(|_| rng.random_range(-0.9f32..0.9)).collect();
        (mlp, x, y, b)
    }

    /// The NLL by the prior's own moments (`GaussianPolicy::eval_batch`: mu_pi and
    /// Sigma_pi^-1), in f64: an independent path to the same loss.
    fn nll_by_the_prior(mlp: &Mlp, head: &HeadConfig, x: &[f32], y: &[f32], b: usize) -> f64 {
        let p = GaussianPolicy::new(mlp.clone(), ObsNormaliser::identity(IN), *head).unwrap();
        let (mut mean, mut iv) = (vec![0.0; b * ACTION_DIM], vec![0.0; b * ACTION_DIM]);
        p.eval_batch(x, b, &mut mean, &mut iv);
        let total: f64 = (0..b * ACTION_DIM)
            .map(|i| {
                let (e, iv) = (y[i] as f64 - mean[i] as f64, iv[i] as f64);
                0.5 * (e * e * iv - iv.ln())
            })
            .sum();
        total / (b * ACTION_DIM) as f64
    }

    fn worst_fd_error(mlp: &Mlp, grad: &[f32], f: impl Fn(&Mlp) -> f64) -> f64 {
        let h = 1e-2f32;
        let mut worst = 0.0f64;
        for (i, &g) in grad.iter().enumerate() {
            let mut p = mlp.clone();
            p.params_mut()[i] += h;
            let lp = f(&p);
            p.params_mut()[i] -= 2.0 * h;
            let lm = f(&p);
            let fd = (lp - lm) / (2.0 * h as f64);
            worst = worst.max((fd - g as f64).abs() / (fd.abs() + g.abs() as f64).max(1e-3));
        }
        worst
    }

    #[test]
    fn the_nll_gradient_matches_finite_differences_of_the_priors_own_nll() {
        let head = HeadConfig::new(ACTION_DIM);
        let (mlp, x, y, b) = setup(3);
        let (loss, grad) = loss_and_grad(&mlp, BcLoss::GaussianNll, &head, &x, &y);
        let reference = nll_by_the_prior(&mlp, &head, &x, &y, b);
        assert!((loss - reference).abs() < 1e-4 * reference.abs().max(1.0), "{loss} vs {reference}");
        let worst = worst_fd_error(&mlp, &grad, |m| nll_by_the_prior(m, &head, &x, &y, b));
        assert!(worst < 2e-2, "worst relative gradient error {worst}");
        // Both heads learn: the log-std bias has a gradient.
        let last = mlp.bias_range(mlp.num_layers() - 1);
        assert!(grad[last.start + ACTION_DIM..last.end].iter().any(|&g| g != 0.0));
    }

    #[test]
    fn the_mse_gradient_matches_finite_differences_and_leaves_the_log_std_alone() {
        let head = HeadConfig::new(ACTION_DIM);
        let (mlp, x, y, b) = setup(4);
        let (loss, grad) = loss_and_grad(&mlp, BcLoss::Mse, &head, &x, &y);
        let mse_of = |m: &Mlp| -> f64 {
            let out = m.forward(&x, b, &mut Workspace::new()).to_vec();
            let total: f64 = (0..b)
                .flat_map(|r| (0..ACTION_DIM).map(move |k| (r, k)))
                .map(|(r, k)| ((out[r * 14 + k] as f64).tanh() - y[r * ACTION_DIM + k] as f64).powi(2))
                .sum();
            total / (b * ACTION_DIM) as f64
        };
        assert!((loss - mse_of(&mlp)).abs() < 1e-6);
        assert!(worst_fd_error(&mlp, &grad, mse_of) < 2e-2);
        let last = mlp.bias_range(mlp.num_layers() - 1);
        assert!(grad[last.start + ACTION_DIM..last.end].iter().all(|&g| g == 0.0));
    }

    #[test]
    fn the_log_std_nll_moves_only_the_log_std_head_and_agrees_with_the_full_nll_there() {
        let head = HeadConfig::new(ACTION_DIM);
        let (mlp, x, y, _) = setup(5);
        let (l_full, g_full) = loss_and_grad(&mlp, BcLoss::GaussianNll, &head, &x, &y);
        let (l_head, g_head) = loss_and_grad(&mlp, BcLoss::LogStdNll, &head, &x, &y);
        assert_eq!(l_full, l_head, "the same loss");
        let last = mlp.num_layers() - 1;
        let (n_in, n_out) = mlp.layer_dims(last);
        let (kr, br) = (mlp.kernel_range(last), mlp.bias_range(last));
        let in_head = |i: usize| {
            (br.start + ACTION_DIM..br.end).contains(&i)
                || (kr.contains(&i) && (i - kr.start) % n_out >= ACTION_DIM)
        };
        let mut head_entries = 0;
        for (i, (&a, &b)) in g_full.iter().zip(&g_head).enumerate() {
            if in_head(i) {
                // The log-std outputs' own weights get the full NLL's gradient (the mean's
                // dL/dm does not reach them).
                assert!((a - b).abs() <= 1e-6 * a.abs().max(1.0), "param {i}: {a} vs {b}");
                head_entries += 1;
            } else {
                assert_eq!(b, 0.0, "param {i} outside the log-std head moved");
            }
        }
        assert_eq!(head_entries, (n_in + 1) * ACTION_DIM);
        assert!(g_head.iter().any(|&g| g != 0.0));
    }

    #[test]
    fn the_nll_widens_the_prior_where_it_errs_and_narrows_it_where_it_does_not() {
        let head = HeadConfig::new(ACTION_DIM);
        // m = 0: mu = 0, Sigma = s^2 + floor. raw = 0: log_std = -2, s^2 = e^-4 ~ 0.018.
        let (l_far, _, draw_far) = nll_element(&head, 0.0, 0.0, 0.5); // error^2 0.25 > Sigma
        let (l_near, _, draw_near) = nll_element(&head, 0.0, 0.0, 0.01); // error^2 1e-4 < Sigma
        assert!(draw_far < 0.0, "a larger std lowers the loss of a large error: {draw_far}");
        assert!(draw_near > 0.0, "a smaller std lowers the loss of a small error: {draw_near}");
        // Hand value: v = e^-4 + 1e-3; L = 0.5 (0.25 / v + ln v).
        let v = (-4.0f64).exp() + 1e-3;
        assert!((l_far - 0.5 * (0.25 / v + v.ln())).abs() < 1e-6); // var_floor is an f32
        assert!(l_near < l_far);
    }
}
