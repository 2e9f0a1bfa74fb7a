//! A small multilayer perceptron written by hand: swish (SiLU) hidden layers, a
//! linear output layer, batched forward into caller-provided scratch. The backward
//! pass (parameter gradients) belongs to training: `pgcem_train::backprop`, which
//! reads the activations this forward pass keeps in the [`Workspace`].
//!
//! Why not a tensor library (candle etc.): the networks are tiny (a 4 x 64 policy),
//! the prior's inference must be bitwise row-independent and allocation-free inside
//! rollouts, and the machines have 2 cores. Plain f32 loops give all three: each
//! output element is accumulated in one fixed order that does not depend on the
//! batch size or on the thread count, no buffer is allocated once the [`Workspace`]
//! has grown to the largest batch, and there is no thread pool or kernel launch
//! overhead. The forward pass is checked against an independent f64 implementation
//! ([`forward_f64_reference`]) in the tests; the backward pass against finite
//! differences of the same reference in `pgcem_train`.
//!
//! Parameter layout (one flat `Vec<f32>`, so Adam and gradient clipping work on
//! one slice): for each layer `l` with `n_in` inputs and `n_out` outputs, first the
//! kernel `W_l` (`n_in x n_out`, row-major: `W_l[k * n_out + j]` multiplies input
//! `k` into output `j`, the Flax/Brax "kernel" convention), then the bias `b_l`
//! (`n_out`).

use rand::Rng;
use std::ops::Range;

/// Errors in building an MLP from sizes or parameters.
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum MlpError {
    #[error("an MLP needs at least an input and an output size, got layer sizes {0:?}")]
    TooFewLayers(Vec<usize>),
    #[error("layer sizes must all be positive, got {0:?}")]
    ZeroSize(Vec<usize>),
    #[error("layer sizes {sizes:?} need {expected} parameters, got {got}")]
    ParamCount { sizes: Vec<usize>, expected: usize, got: usize },
}

/// `exp(x)` in plain f32 arithmetic (Cephes `expf`: Cody-Waite range reduction
/// `x = n ln 2 + r`, a degree-6 polynomial for `e^r`, `2^n` from the exponent bits),
/// relative error below 1e-7. Unlike a libm call it vectorises, and it gives the same
/// bits on every IEEE machine. Inputs are clamped to [-87, 88] (results stay normal).
#[inline]
pub fn exp_f32(x: f32) -> f32 {
    const LOG2E: f32 = std::f32::consts::LOG2_E;
    const LN2_HI: f32 = 0.693_359_4;
    const LN2_LO: f32 = -2.121_944_4e-4;
    // Adding 1.5 * 2^23 rounds to an integer n, held in the low mantissa bits.
    const ROUND: f32 = 12_582_912.0;
    const ROUND_BITS: i32 = 0x4B40_0000;
    let x = if x < -87.0 { -87.0 } else { x };
    let x = if x > 88.0 { 88.0 } else { x };
    let t = x * LOG2E + ROUND;
    let n = t - ROUND;
    let r = (x - n * LN2_HI) - n * LN2_LO;
    let mut p = 1.987_569_1e-4f32;
    p = p * r + 1.398_199_9e-3;
    p = p * r + 8.333_452e-3;
    p = p * r + 4.166_579_6e-2;
    p = p * r + 1.666_666_5e-1;
    p = p * r + 0.5;
    let y = p * r * r + r + 1.0;
    let n_int = (t.to_bits() as i32).wrapping_sub(ROUND_BITS);
    y * f32::from_bits(((n_int + 127) as u32) << 23)
}

/// Logistic sigmoid `1 / (1 + e^-x)` (through [`exp_f32`]).
#[inline]
pub fn sigmoid(x: f32) -> f32 {
    1.0 / (1.0 + exp_f32(-x))
}

/// Swish / SiLU activation `z * sigmoid(z)`.
#[inline]
pub fn swish(z: f32) -> f32 {
    z * sigmoid(z)
}

/// A fully connected network `sizes[0] -> sizes[1] -> ... -> sizes[L]` with swish
/// between layers and a linear last layer.
#[derive(Debug, Clone, PartialEq)]
pub struct Mlp {
    sizes: Vec<usize>,
    params: Vec<f32>,
}

impl Mlp {
    /// An MLP with all parameters zero.
    pub fn zeros(sizes: &[usize]) -> Result<Self, MlpError> {
        let n = Self::param_count(sizes)?;
        Ok(Self { sizes: sizes.to_vec(), params: vec![0.0; n] })
    }

    /// An MLP from an existing flat parameter vector (layout in the module docs).
    pub fn from_params(sizes: &[usize], params: Vec<f32>) -> Result<Self, MlpError> {
        let expected = Self::param_count(sizes)?;
        if params.len() != expected {
            return Err(MlpError::ParamCount { sizes: sizes.to_vec(), expected, got: params.len() });
        }
        Ok(Self { sizes: sizes.to_vec(), params })
    }

    /// LeCun-uniform initialisation (`U(-sqrt(3/n_in), sqrt(3/n_in))`, unit variance
    /// gain for the hidden layers, the Flax default family), zero biases; the last
    /// layer's kernel is further scaled by `last_layer_scale` (small values make the
    /// initial policy mean close to zero).
    pub fn init<R: Rng>(sizes: &[usize], last_layer_scale: f32, rng: &mut R) -> Result<Self, MlpError> {
        let mut mlp = Self::zeros(sizes)?;
        let layers = mlp.num_layers();
        for l in 0..layers {
            let (n_in, _) = mlp.layer_dims(l);
            let mut bound = (3.0 / n_in as f32).sqrt();
            if l + 1 == layers {
                bound *= last_layer_scale;
            }
            let range = mlp.kernel_range(l);
            for w in &mut mlp.params[range] {
                *w = rng.random_range(-1.0f32..=1.0) * bound;
            }
        }
        Ok(mlp)
    }

    /// Number of parameters needed by `sizes` (validates the sizes).
    pub fn param_count(sizes: &[usize]) -> Result<usize, MlpError> {
        if sizes.len() < 2 {
            return Err(MlpError::TooFewLayers(sizes.to_vec()));
        }
        if sizes.contains(&0) {
            return Err(MlpError::ZeroSize(sizes.to_vec()));
        }
        Ok(sizes.windows(2).map(|w| w[0] * w[1] + w[1]).sum())
    }

    pub fn sizes(&self) -> &[usize] {
        &self.sizes
    }
    pub fn in_dim(&self) -> usize {
        self.sizes[0]
    }
    pub fn out_dim(&self) -> usize {
        self.sizes[self.sizes.len() - 1]
    }
    /// Number of weight layers (`sizes.len() - 1`).
    pub fn num_layers(&self) -> usize {
        self.sizes.len() - 1
    }
    /// `(n_in, n_out)` of layer `l`.
    pub fn layer_dims(&self, l: usize) -> (usize, usize) {
        (self.sizes[l], self.sizes[l + 1])
    }
    pub fn params(&self) -> &[f32] {
        &self.params
    }
    pub fn params_mut(&mut self) -> &mut [f32] {
        &mut self.params
    }
    pub fn num_params(&self) -> usize {
        self.params.len()
    }

    fn layer_offset(&self, l: usize) -> usize {
        self.sizes[..=l].windows(2).map(|w| w[0] * w[1] + w[1]).sum()
    }
    /// Index range of layer `l`'s kernel inside [`Self::params`].
    pub fn kernel_range(&self, l: usize) -> Range<usize> {
        let (n_in, n_out) = self.layer_dims(l);
        let start = self.layer_offset(l);
        start..start + n_in * n_out
    }
    /// Index range of layer `l`'s bias inside [`Self::params`].
    pub fn bias_range(&self, l: usize) -> Range<usize> {
        let (n_in, n_out) = self.layer_dims(l);
        let start = self.layer_offset(l) + n_in * n_out;
        start..start + n_out
    }
    pub fn kernel(&self, l: usize) -> &[f32] {
        &self.params[self.kernel_range(l)]
    }
    pub fn bias(&self, l: usize) -> &[f32] {
        &self.params[self.bias_range(l)]
    }

    /// Forward pass for `batch` rows of `x` (`batch x in_dim`, row-major). Keeps every
    /// layer's activations and sigmoids in `ws` (for training's backward pass) and returns the output
    /// (`batch x out_dim`). Each output row depends only on its input row, with one
    /// fixed summation order, so results are bit-identical for any batch split.
    /// Allocates only when `ws` has never seen a batch this large.
    pub fn forward<'w>(&self, x: &[f32], batch: usize, ws: &'w mut Workspace) -> &'w [f32] {
        assert_eq!(x.len(), batch * self.in_dim(), "Mlp::forward: input length != batch * in_dim");
        ws.prepare(&self.sizes, batch);
        ws.acts[0][..x.len()].copy_from_slice(x);
        let layers = self.num_layers();
        for l in 0..layers {
            let (n_in, n_out) = self.layer_dims(l);
            let (kernel, bias) = (self.kernel(l), self.bias(l));
            let (below, above) = ws.acts.split_at_mut(l + 1);
            let (input, out) = (&below[l][..batch * n_in], &mut above[0][..batch * n_out]);
            dense_rows(kernel, bias, input, out, batch, n_in, n_out);
            if l + 1 < layers {
                for (a, s) in out.iter_mut().zip(ws.sig[l][..batch * n_out].iter_mut()) {
                    let z = *a;
                    *s = sigmoid(z);
                    *a = z * *s;
                }
            }
        }
        &ws.acts[layers][..batch * self.out_dim()]
    }
}

/// One dense layer for `batch` rows: `z[r, j] = b[j] + sum_k x[r, k] W[k, j]`, each
/// sum accumulated in increasing `k`. Rows go in blocks of 4 and columns in blocks of
/// 8 (then 4, then 1) so that enough independent accumulators are in flight; blocking
/// only groups independent sums, it never changes the order inside one, so every
/// output is bit-identical whatever the batch size or the row's position in it.
fn dense_rows(
    kernel: &[f32],
    bias: &[f32],
    x: &[f32],
    z: &mut [f32],
    batch: usize,
    n_in: usize,
    n_out: usize,
) {
    let mut r = 0;
    while r + 4 <= batch {
        dense_cols::<4>(
            kernel,
            bias,
            &x[r * n_in..(r + 4) * n_in],
            &mut z[r * n_out..(r + 4) * n_out],
            n_in,
            n_out,
        );
        r += 4;
    }
    while r < batch {
        dense_cols::<1>(
            kernel,
            bias,
            &x[r * n_in..(r + 1) * n_in],
            &mut z[r * n_out..(r + 1) * n_out],
            n_in,
            n_out,
        );
        r += 1;
    }
}

#[inline(always)]
fn dense_cols<const R: usize>(
    kernel: &[f32],
    bias: &[f32],
    x: &[f32],
    z: &mut [f32],
    n_in: usize,
    n_out: usize,
) {
    let mut j = 0;
    while j + 8 <= n_out {
        dense_block::<R, 8>(kernel, bias, x, z, n_in, n_out, j);
        j += 8;
    }
    while j + 4 <= n_out {
        dense_block::<R, 4>(kernel, bias, x, z, n_in, n_out, j);
        j += 4;
    }
    while j < n_out {
        dense_block::<R, 1>(kernel, bias, x, z, n_in, n_out, j);
        j += 1;
    }
}

/// Rows `0..R` x columns `j0..j0 + W` of [`dense_rows`] in fixed-size accumulators.
#[inline(always)]
fn dense_block<const R: usize, const W: usize>(
    kernel: &[f32],
    bias: &[f32],
    x: &[f32],
    z: &mut [f32],
    n_in: usize,
    n_out: usize,
    j0: usize,
) {
    let mut acc = [[0.0f32; W]; R];
    for a in acc.iter_mut() {
        a.copy_from_slice(&bias[j0..j0 + W]);
    }
    for k in 0..n_in {
        let w = &kernel[k * n_out + j0..k * n_out + j0 + W];
        for (r, a) in acc.iter_mut().enumerate() {
            let xk = x[r * n_in + k];
            for i in 0..W {
                a[i] += w[i] * xk;
            }
        }
    }
    for (r, a) in acc.iter().enumerate() {
        z[r * n_out + j0..r * n_out + j0 + W].copy_from_slice(a);
    }
}

/// Scratch memory for [`Mlp::forward`]: per-layer activations and
/// sigmoids of the hidden pre-activations for a batch. It only grows, so after the largest batch has been
/// seen no call allocates. One workspace can serve networks of different shapes.
#[derive(Debug, Default, Clone)]
pub struct Workspace {
    /// `acts[0]` = input, `acts[l + 1]` = output of layer `l`.
    acts: Vec<Vec<f32>>,
    /// `sig[l]` = sigmoid of hidden layer `l`'s pre-activation (for swish').
    sig: Vec<Vec<f32>>,
    /// Batch of the last prepared pass.
    batch: usize,
}

impl Workspace {
    pub fn new() -> Self {
        Self::default()
    }

    /// Rows of the last forward pass.
    pub fn batch(&self) -> usize {
        self.batch
    }

    /// Input of layer `l` in the last forward pass (`acts[0]` is the network's
    /// input, `acts[l]` the output of layer `l - 1`); longer than `batch x n_in`
    /// when an earlier pass was larger.
    pub fn layer_input(&self, l: usize) -> &[f32] {
        &self.acts[l]
    }

    /// Sigmoid of hidden layer `l`'s pre-activation in the last forward pass (the
    /// swish derivative needs it).
    pub fn hidden_sigmoid(&self, l: usize) -> &[f32] {
        &self.sig[l]
    }

    fn prepare(&mut self, sizes: &[usize], batch: usize) {
        let layers = sizes.len() - 1;
        if self.acts.len() < layers + 1 {
            self.acts.resize_with(layers + 1, Vec::new);
        }
        if self.sig.len() < layers {
            self.sig.resize_with(layers, Vec::new);
        }
        grow(&mut self.acts[0], batch * sizes[0]);
        for l in 0..layers {
            grow(&mut self.sig[l], batch * sizes[l + 1]);
            grow(&mut self.acts[l + 1], batch * sizes[l + 1]);
        }
        self.batch = batch;
    }
}

fn grow(v: &mut Vec<f32>, len: usize) {
    if v.len() < len {
        v.resize(len, 0.0);
    }
}

/// An independent f64 forward pass of `mlp`'s architecture with parameters
/// `params` (same layout as [`Mlp::params`]) for one input row: explicit loops over
/// `W[k][j]`, swish by its definition. A reference for tests of the f32 forward
/// pass here and of the backward pass in training; not for inference.
pub fn forward_f64_reference(mlp: &Mlp, params: &[f64], x: &[f64]) -> Vec<f64> {
    let mut a = x.to_vec();
    let layers = mlp.num_layers();
    for l in 0..layers {
        let (n_in, n_out) = mlp.layer_dims(l);
        let (kr, br) = (mlp.kernel_range(l), mlp.bias_range(l));
        let mut z = vec![0.0; n_out];
        for j in 0..n_out {
            z[j] = params[br.start + j];
            for k in 0..n_in {
                z[j] += a[k] * params[kr.start + k * n_out + j];
            }
        }
        a = if l + 1 == layers { z } else { z.iter().map(|&v| v / (1.0 + (-v).exp())).collect() };
    }
    a
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn exp_matches_libm_to_a_few_ulps() {
        let mut worst: f64 = 0.0;
        for i in -86_900..=87_900 {
            let x = i as f32 * 1e-3;
            let e = (x as f64).exp();
            worst = worst.max(((exp_f32(x) as f64) - e).abs() / e);
        }
        assert!(worst < 2e-7, "worst relative error {worst}");
        assert_eq!(exp_f32(0.0), 1.0);
        assert!(exp_f32(-1000.0) > 0.0 && exp_f32(1000.0).is_finite());
    }

    #[test]
    fn swish_matches_hand_values() {
        assert_eq!(swish(0.0), 0.0);
        // 1 / (1 + e^-1) = 0.7310585786
        assert!((swish(1.0) - 0.731_058_6).abs() < 1e-6);
        assert!((swish(-2.0) - (-2.0 * 0.119_202_92)).abs() < 1e-6);
        assert!(swish(-200.0).abs() < 1e-30 && swish(200.0) == 200.0);
    }

    #[test]
    fn dense_layer_matches_hand_computation() {
        // 2 -> 3 linear net: W = [[1,2,3],[4,5,6]], b = [0.5,-1,0]; x = [1,-1].
        let params = vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 0.5, -1.0, 0.0];
        let mlp = Mlp::from_params(&[2, 3], params).unwrap();
        let mut ws = Workspace::new();
        let y = mlp.forward(&[1.0, -1.0], 1, &mut ws);
        assert_eq!(y, &[1.0 - 4.0 + 0.5, 2.0 - 5.0 - 1.0, 3.0 - 6.0]);
    }

    #[test]
    fn rejects_bad_sizes_and_param_counts() {
        assert!(matches!(Mlp::zeros(&[3]), Err(MlpError::TooFewLayers(_))));
        assert!(matches!(Mlp::zeros(&[3, 0, 2]), Err(MlpError::ZeroSize(_))));
        let e = Mlp::from_params(&[2, 3], vec![0.0; 8]).unwrap_err();
        assert_eq!(e.to_string(), "layer sizes [2, 3] need 9 parameters, got 8");
    }

    #[test]
    fn forward_matches_the_f64_reference() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let sizes = [5, 8, 6, 3];
        let mut mlp = Mlp::init(&sizes, 1.0, &mut rng).unwrap();
        for p in mlp.params_mut() {
            *p += rng.random_range(-0.2f32..0.2); // non-zero biases too
        }
        let batch = 4;
        let x: Vec<f32> = (0..batch * 5).map(|_| rng.random_range(-2.0f32..2.0)).collect();
        let mut ws = Workspace::new();
        let y = mlp.forward(&x, batch, &mut ws).to_vec();
        let p64: Vec<f64> = mlp.params().iter().map(|&v| v as f64).collect();
        for r in 0..batch {
            let xr: Vec<f64> = x[r * 5..(r + 1) * 5].iter().map(|&v| v as f64).collect();
            let yr = forward_f64_reference(&mlp, &p64, &xr);
            for j in 0..3 {
                assert!(
                    (yr[j] - y[r * 3 + j] as f64).abs() < 1e-5,
                    "row {r} output {j}: {} vs {}",
                    yr[j],
                    y[r * 3 + j]
                );
            }
        }
        assert_eq!(ws.batch(), batch);
        assert_eq!(&ws.layer_input(0)[..x.len()], &x[..]);
    }
}
