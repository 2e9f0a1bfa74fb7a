//! The backward pass of the hand-written MLP (`pgcem_worker::policy::mlp`):
//! parameter gradients from the activations its forward pass keeps in the
//! [`Workspace`]. Only training needs it, so it lives here and not beside the
//! prior's inference.

use pgcem_worker::policy::mlp::{Mlp, Workspace};

/// Derivative of swish from its sigmoid `s` and value `a = z s`:
/// `d/dz (z s) = s + z s (1 - s) = s + a (1 - s)`.
#[inline]
pub fn swish_grad(s: f32, a: f32) -> f32 {
    s + a * (1.0 - s)
}

/// Scratch of the backward pass (dL/dz of the current layer and dL/da of the one
/// below); it only grows.
#[derive(Debug, Default, Clone)]
pub struct Backprop {
    delta: Vec<f32>,
    prev: Vec<f32>,
}

impl Backprop {
    pub fn new() -> Self {
        Self::default()
    }

    /// Backward pass for the batch of the last `mlp.forward` on `ws`: given
    /// `grad_out = dL/d output` (`batch x out_dim`), ADDS `dL/d params` into `grad`
    /// (same layout as [`Mlp::params`]).
    pub fn backward(&mut self, mlp: &Mlp, ws: &Workspace, batch: usize, grad_out: &[f32], grad: &mut [f32]) {
        assert_eq!(grad_out.len(), batch * mlp.out_dim(), "backward: grad_out length");
        assert_eq!(grad.len(), mlp.num_params(), "backward: grad length");
        assert!(ws.batch() >= batch, "backward: the workspace holds no forward pass of this batch");
        let widest = mlp.sizes().iter().copied().max().unwrap_or(0);
        for v in [&mut self.delta, &mut self.prev] {
            if v.len() < batch * widest {
                v.resize(batch * widest, 0.0);
            }
        }
        let layers = mlp.num_layers();
        let Backprop { delta, prev } = self;
        delta[..grad_out.len()].copy_from_slice(grad_out);
        for l in (0..layers).rev() {
            let (n_in, n_out) = mlp.layer_dims(l);
            let dz = &mut delta[..batch * n_out];
            if l + 1 < layers {
                let s = &ws.hidden_sigmoid(l)[..batch * n_out];
                let a = &ws.layer_input(l + 1)[..batch * n_out];
                for ((d, &s), &a) in dz.iter_mut().zip(s).zip(a) {
                    *d *= swish_grad(s, a);
                }
            }
            let input = &ws.layer_input(l)[..batch * n_in];
            let (kr, br) = (mlp.kernel_range(l), mlp.bias_range(l));
            let (gk, gb) = grad[kr.start..br.end].split_at_mut(kr.len());
            for dz_r in dz.chunks_exact(n_out) {
                for (g, &d) in gb.iter_mut().zip(dz_r) {
                    *g += d;
                }
            }
            accumulate_kernel_grad(gk, input, dz, batch, n_in, n_out);
            if l > 0 {
                let kernel = mlp.kernel(l);
                let da = &mut prev[..batch * n_in];
                for r in 0..batch {
                    let dz_r = &dz[r * n_out..(r + 1) * n_out];
                    for k in 0..n_in {
                        da[r * n_in + k] = dot(&kernel[k * n_out..(k + 1) * n_out], dz_r);
                    }
                }
                std::mem::swap(delta, prev);
            }
        }
    }
}

/// `gk[k, j] += sum_r x[r, k] dz[r, j]`, four rows at a time (one read-modify-write
/// of `gk` per four products; the grouping of the row sum is free in training).
fn accumulate_kernel_grad(gk: &mut [f32], x: &[f32], dz: &[f32], batch: usize, n_in: usize, n_out: usize) {
    let mut r = 0;
    while r + 4 <= batch {
        let d = [0, 1, 2, 3].map(|i| &dz[(r + i) * n_out..(r + i + 1) * n_out]);
        for k in 0..n_in {
            let a = [0, 1, 2, 3].map(|i| x[(r + i) * n_in + k]);
            for (j, g) in gk[k * n_out..(k + 1) * n_out].iter_mut().enumerate() {
                *g += ((a[0] * d[0][j] + a[1] * d[1][j]) + a[2] * d[2][j]) + a[3] * d[3][j];
            }
        }
        r += 4;
    }
    for r in r..batch {
        let d = &dz[r * n_out..(r + 1) * n_out];
        for k in 0..n_in {
            let a = x[r * n_in + k];
            for (g, &dj) in gk[k * n_out..(k + 1) * n_out].iter_mut().zip(d) {
                *g += a * dj;
            }
        }
    }
}

/// Dot product with 8 fixed partial sums (deterministic, vectorisable).
#[inline]
fn dot(a: &[f32], b: &[f32]) -> f32 {
    let mut acc = [0.0f32; 8];
    let chunks = a.len() / 8;
    for c in 0..chunks {
        for i in 0..8 {
            acc[i] += a[c * 8 + i] * b[c * 8 + i];
        }
    }
    let mut s = ((acc[0] + acc[4]) + (acc[1] + acc[5])) + ((acc[2] + acc[6]) + (acc[3] + acc[7]));
    for i in chunks * 8..a.len() {
        s += a[i] * b[i];
    }
    s
}

/// The summed loss and gradient of parallel chunks' `(loss, gradient)` parts
/// (`n_params` long each).
pub fn sum_parts(parts: Vec<(f64, Vec<f32>)>, n_params: usize) -> (f64, Vec<f32>) {
    let mut grad = vec![0.0f32; n_params];
    let mut total = 0.0;
    for (l, g) in parts {
        total += l;
        grad.iter_mut().zip(&g).for_each(|(a, b)| *a += b);
    }
    (total, grad)
}

#[cfg(test)]
mod tests {
    use super::*;
    use pgcem_worker::policy::mlp::{forward_f64_reference, sigmoid, swish};
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn rel_err(a: f64, b: f64) -> f64 {
        (a - b).abs() / (a.abs() + b.abs()).max(1e-3)
    }

    #[test]
    fn swish_grad_matches_hand_value_and_finite_difference() {
        // d/dz at 0 is 1/2.
        assert!((swish_grad(sigmoid(0.0), swish(0.0)) - 0.5).abs() < 1e-7);
        let h = 1e-3f64;
        let f = |z: f64| z / (1.0 + (-z).exp());
        let fd = (f(0.7 + h) - f(0.7 - h)) / (2.0 * h);
        assert!((swish_grad(sigmoid(0.7), swish(0.7)) as f64 - fd).abs() < 1e-5);
    }

    #[test]
    fn backward_matches_finite_differences_of_the_f64_reference() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let sizes = [5, 8, 6, 3];
        let mut mlp = Mlp::init(&sizes, 1.0, &mut rng).unwrap();
        for p in mlp.params_mut() {
            *p += rng.random_range(-0.2f32..0.2); // non-zero biases too
        }
        let batch = 5; // one block of four rows and a remainder row
        let x: Vec<f32> = (0..batch * 5).map(|_| rng.random_range(-2.0f32..2.0)).collect();
        // Loss L = sum_rows sum_j c[r, j] * y[r, j] with random weights c.
        let c: Vec<f32> = (0..batch * 3).map(|_| rng.random_range(-1.0f32..1.0)).collect();
        let loss64 = |p: &[f64]| -> f64 {
            let mut s = 0.0;
            for r in 0..batch {
                let xr: Vec<f64> = x[r * 5..(r + 1) * 5].iter().map(|&v| v as f64).collect();
                let yr = forward_f64_reference(&mlp, p, &xr);
                s += (0..3).map(|j| c[r * 3 + j] as f64 * yr[j]).sum::<f64>();
            }
            s
        };
        let mut ws = Workspace::new();
        mlp.forward(&x, batch, &mut ws);
        let mut grad = vec![0.0f32; mlp.num_params()];
        Backprop::new().backward(&mlp, &ws, batch, &c, &mut grad);
        let p64: Vec<f64> = mlp.params().iter().map(|&v| v as f64).collect();
        let h = 1e-6;
        let mut worst: f64 = 0.0;
        for i in 0..p64.len() {
            let mut pp = p64.clone();
            pp[i] += h;
            let lp = loss64(&pp);
            pp[i] -= 2.0 * h;
            let lm = loss64(&pp);
            worst = worst.max(rel_err((lp - lm) / (2.0 * h), grad[i] as f64));
        }
        assert!(worst < 1e-3, "worst relative gradient error {worst}");
    }

    #[test]
    fn backward_accumulates_into_grad() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let mlp = Mlp::init(&[3, 4, 2], 1.0, &mut rng).unwrap();
        let x = [0.3, -0.2, 0.9];
        let g_out = [1.0, -0.5];
        let mut ws = Workspace::new();
        let mut bp = Backprop::new();
        mlp.forward(&x, 1, &mut ws);
        let mut once = vec![0.0; mlp.num_params()];
        bp.backward(&mlp, &ws, 1, &g_out, &mut once);
        let mut twice = once.clone();
        mlp.forward(&x, 1, &mut ws);
        bp.backward(&mlp, &ws, 1, &g_out, &mut twice);
        for (a, b) in once.iter().zip(&twice) {
            assert!((2.0 * a - b).abs() <= 1e-6 * a.abs().max(1.0));
        }
    }
}
