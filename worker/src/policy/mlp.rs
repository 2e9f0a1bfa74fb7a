//! A small multilayer perceptron written by hand: swish (SiLU) hidden layers, a
//! linear output layer, batched forward into caller-provided scratch. The backward
//! pass (parameter gradients) belongs to training: `pgcem_train::backprop`, which
//! reads the activations this forward pass keeps in the [`Workspace`].
//!
//! Why not a tensor library (candle etc.) or a GEMM crate: the networks are tiny (the
//! shipped prior is 62 -> 4 x 128 -> 14), the prior's inference must be bitwise
//! row-independent and allocation-free inside rollouts, and its bits must not depend
//! on the machine (workers on several hosts must agree with the planner). Plain f32
//! loops give all of it: each output element is accumulated in one fixed order that
//! does not depend on the batch size or on the thread count, with separate multiply
//! and add (GEMM crates use fused multiply-add where the CPU has it, which rounds
//! differently), no buffer is allocated once the [`Workspace`] has grown to the
//! largest batch, and there is no thread pool or kernel launch overhead. For speed
//! the kernels are re-laid out once into column panels (kept with the [`Mlp`], redone
//! after [`Mlp::params_mut`]) and the layer is compiled again for AVX2 and for
//! AVX-512F (the widest the CPU has is picked at run time); `cargo run --release -p
//! pgcem-worker --example mlp_speed` times one forward pass of the shipped architecture. The forward pass is checked against an independent f64 implementation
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
use std::sync::OnceLock;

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
#[derive(Debug, Clone)]
pub struct Mlp {
    sizes: Vec<usize>,
    params: Vec<f32>,
    /// The kernels re-laid out for [`dense_rows`] ([`pack_kernel`]), made on the first
    /// forward pass after the parameters last changed. A cache: equality ignores it.
    packed: OnceLock<Vec<f32>>,
}

impl PartialEq for Mlp {
    fn eq(&self, other: &Self) -> bool {
        self.sizes == other.sizes && self.params == other.params
    }
}

impl Mlp {
    /// An MLP with all parameters zero.
    pub fn zeros(sizes: &[usize]) -> Result<Self, MlpError> {
        let n = Self::param_count(sizes)?;
        Ok(Self { sizes: sizes.to_vec(), params: vec![0.0; n], packed: OnceLock::new() })
    }

    /// An MLP from an existing flat parameter vector (layout in the module docs).
    pub fn from_params(sizes: &[usize], params: Vec<f32>) -> Result<Self, MlpError> {
        let expected = Self::param_count(sizes)?;
        if params.len() != expected {
            return Err(MlpError::ParamCount { sizes: sizes.to_vec(), expected, got: params.len() });
        }
        Ok(Self { sizes: sizes.to_vec(), params, packed: OnceLock::new() })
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
        self.packed = OnceLock::new();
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
        let packed = self.packed.get_or_init(|| self.pack_kernels());
        let layers = self.num_layers();
        let mut offset = 0;
        for l in 0..layers {
            let (n_in, n_out) = self.layer_dims(l);
            let kernel = &packed[offset..offset + n_in * n_out];
            offset += n_in * n_out;
            let bias = self.bias(l);
            let (below, above) = ws.acts.split_at_mut(l + 1);
            let (input, out) = (&below[l][..batch * n_in], &mut above[0][..batch * n_out]);
            let sig = (l + 1 < layers).then(|| &mut ws.sig[l][..batch * n_out]);
            layer(&Dense { kernel, bias, x: input, batch, n_in, n_out }, out, sig);
        }
        &ws.acts[layers][..batch * self.out_dim()]
    }

    /// Every layer's kernel through [`pack_kernel`], one after the other.
    fn pack_kernels(&self) -> Vec<f32> {
        let mut packed = Vec::with_capacity(self.params.len());
        for l in 0..self.num_layers() {
            let (n_in, n_out) = self.layer_dims(l);
            pack_kernel(self.kernel(l), n_in, n_out, &mut packed);
        }
        packed
    }
}

/// Column-block widths of [`dense_rows`], widest first: 16 outputs at a time, then
/// 8, 4 and 1 for the remainder.
const BLOCK_WIDTHS: [usize; 4] = [16, 8, 4, 1];

/// Calls `f(j0, width)` for the column blocks of a layer with `n_out` outputs, in order.
fn for_column_blocks(n_out: usize, mut f: impl FnMut(usize, usize)) {
    let mut j0 = 0;
    for w in BLOCK_WIDTHS {
        while j0 + w <= n_out {
            f(j0, w);
            j0 += w;
        }
    }
}

/// Appends a row-major `n_in x n_out` kernel to `out` as column panels: for each
/// column block `j0..j0 + width` of [`for_column_blocks`], the `n_in x width`
/// sub-matrix, row-major. A panel is then one contiguous run that [`dense_block`]
/// reads front to back (the row-major kernel would be read at a stride of `n_out`
/// floats, which maps many rows onto the same few cache sets).
fn pack_kernel(kernel: &[f32], n_in: usize, n_out: usize, out: &mut Vec<f32>) {
    for_column_blocks(n_out, |j0, width| {
        for k in 0..n_in {
            out.extend_from_slice(&kernel[k * n_out + j0..k * n_out + j0 + width]);
        }
    });
}

/// The inputs of one dense layer: `batch` rows of `x` (`batch x n_in`) times the
/// packed `kernel` ([`pack_kernel`]) plus `bias`.
struct Dense<'a> {
    kernel: &'a [f32],
    bias: &'a [f32],
    x: &'a [f32],
    batch: usize,
    n_in: usize,
    n_out: usize,
}

/// One layer of [`Mlp::forward`] into `z`: [`dense_rows`], then, for a hidden layer
/// (`sig` given), swish in place with the sigmoids kept in `sig`.
///
/// On x86-64 CPUs with AVX-512F or AVX2 (checked at run time; the check is cached) the
/// same code is compiled for 512-bit ([`layer_avx512`]) or 256-bit vectors
/// ([`layer_avx2`]); elsewhere for the baseline SSE2. All do the same IEEE operations
/// in the same order: separate multiply and add (no fused multiply-add, which rounds
/// once instead of twice), so the bits do not depend on which path ran, on which
/// machine, or on the batch split.
fn layer(d: &Dense<'_>, z: &mut [f32], sig: Option<&mut [f32]>) {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx512f") {
        // SAFETY: the CPU has AVX-512F (checked just above), all `layer_avx512` requires.
        unsafe { layer_avx512(d, z, sig) };
        return;
    }
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU has AVX2 (checked just above), all `layer_avx2` requires.
        unsafe { layer_avx2(d, z, sig) };
        return;
    }
    layer_portable(d, z, sig);
}

/// [`layer_portable`] compiled with AVX2 enabled (the body is inlined here, so the
/// compiler vectorises it for 256-bit registers).
///
/// # Safety
/// The CPU must support AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn layer_avx2(d: &Dense<'_>, z: &mut [f32], sig: Option<&mut [f32]>) {
    layer_portable(d, z, sig);
}

/// [`layer_portable`] compiled with AVX-512F enabled (512-bit vectors: one register
/// holds a whole 16-column block of a row).
///
/// # Safety
/// The CPU must support AVX-512F.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn layer_avx512(d: &Dense<'_>, z: &mut [f32], sig: Option<&mut [f32]>) {
    layer_body::<true>(d, z, sig);
}

#[inline(always)]
fn layer_portable(d: &Dense<'_>, z: &mut [f32], sig: Option<&mut [f32]>) {
    layer_body::<false>(d, z, sig);
}

/// The layer; with `PAIRS`, [`dense_rows`] takes 16-column blocks two at a time.
#[inline(always)]
fn layer_body<const PAIRS: bool>(d: &Dense<'_>, z: &mut [f32], sig: Option<&mut [f32]>) {
    dense_rows::<PAIRS>(d.kernel, d.bias, d.x, z, d.batch, d.n_in, d.n_out);
    if let Some(sig) = sig {
        for (a, s) in z.iter_mut().zip(sig.iter_mut()) {
            let v = *a;
            *s = sigmoid(v);
            *a = v * *s;
        }
    }
}

/// One dense layer for `batch` rows: `z[r, j] = b[j] + sum_k x[r, k] W[k, j]`, each
/// sum accumulated in increasing `k`, with `W` given as the panels of [`pack_kernel`].
/// Columns go in blocks of 16 (then 8, 4, 1; with `PAIRS`, for 512-bit registers, two
/// 16-blocks at a time while 32 columns are left), and within one column block rows in
/// blocks of 4, so that the block's panel stays in the L1 cache across the batch and
/// enough independent accumulators are in flight. Blocking only groups independent
/// sums, it never changes the order inside one, so every output is bit-identical
/// whatever the batch size or the row's position in it.
#[inline(always)]
fn dense_rows<const PAIRS: bool>(
    packed: &[f32],
    bias: &[f32],
    x: &[f32],
    z: &mut [f32],
    batch: usize,
    n_in: usize,
    n_out: usize,
) {
    assert!(packed.len() == n_in * n_out && bias.len() == n_out);
    assert!(x.len() == batch * n_in && z.len() == batch * n_out);
    // The same blocks as `for_column_blocks`, spelled out: a closure would not be
    // compiled with the caller's AVX2.
    let (mut j0, mut panels) = (0, packed);
    while PAIRS && j0 + 32 <= n_out {
        panels = dense_cols::<2, 16>(panels, bias, x, z, batch, n_in, n_out, j0);
        j0 += 32;
    }
    while j0 + 16 <= n_out {
        panels = dense_cols::<1, 16>(panels, bias, x, z, batch, n_in, n_out, j0);
        j0 += 16;
    }
    while j0 + 8 <= n_out {
        panels = dense_cols::<1, 8>(panels, bias, x, z, batch, n_in, n_out, j0);
        j0 += 8;
    }
    while j0 + 4 <= n_out {
        panels = dense_cols::<1, 4>(panels, bias, x, z, batch, n_in, n_out, j0);
        j0 += 4;
    }
    while j0 < n_out {
        panels = dense_cols::<1, 1>(panels, bias, x, z, batch, n_in, n_out, j0);
        j0 += 1;
    }
}

/// Columns `j0..j0 + P * W` of [`dense_rows`] for every row, from the `P` consecutive
/// `n_in x W` panels at the front of `panels`; returns the panels after them. `P` = 2
/// puts twice the independent sums in flight, for wide vector registers.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn dense_cols<'p, const P: usize, const W: usize>(
    panels: &'p [f32],
    bias: &[f32],
    x: &[f32],
    z: &mut [f32],
    batch: usize,
    n_in: usize,
    n_out: usize,
    j0: usize,
) -> &'p [f32] {
    let (block, rest) = panels.split_at(P * n_in * W);
    let panel: [&[f32]; P] = std::array::from_fn(|p| &block[p * n_in * W..(p + 1) * n_in * W]);
    let b: [[f32; W]; P] = std::array::from_fn(|p| {
        bias[j0 + p * W..j0 + (p + 1) * W].try_into().expect("bias block of width W")
    });
    let mut r = 0;
    while r + 4 <= batch {
        let acc = dense_block::<P, 4, W>(&panel, &b, &x[r * n_in..(r + 4) * n_in], n_in);
        for (p, a) in acc.iter().enumerate() {
            store_block(a, z, n_out, r, j0 + p * W);
        }
        r += 4;
    }
    while r < batch {
        let acc = dense_block::<P, 1, W>(&panel, &b, &x[r * n_in..(r + 1) * n_in], n_in);
        for (p, a) in acc.iter().enumerate() {
            store_block(a, z, n_out, r, j0 + p * W);
        }
        r += 1;
    }
    rest
}

/// `R` rows (`x`, `R x n_in`) times `P` panels of `n_in x W` plus their bias blocks
/// `b`, in fixed-size accumulators (`P x R x W` of them in registers), each sum in
/// increasing `k`.
#[inline(always)]
#[allow(clippy::needless_range_loop)] // index loops over the fixed sizes: unrolled into registers
fn dense_block<const P: usize, const R: usize, const W: usize>(
    panels: &[&[f32]; P],
    b: &[[f32; W]; P],
    x: &[f32],
    n_in: usize,
) -> [[[f32; W]; R]; P] {
    assert!(panels.iter().all(|p| p.len() == n_in * W) && x.len() == R * n_in);
    let mut acc: [[[f32; W]; R]; P] = std::array::from_fn(|p| [b[p]; R]);
    for k in 0..n_in {
        // SAFETY: k < n_in and each panel holds n_in x W floats (asserted above), so
        // W floats from k * W are in bounds, as is x[r * n_in + k] for r < R.
        let w: [&[f32; W]; P] =
            std::array::from_fn(|p| unsafe { &*(panels[p].as_ptr().add(k * W) as *const [f32; W]) });
        for r in 0..R {
            // SAFETY: r < R and k < n_in, and x holds R x n_in floats (asserted above).
            let xk = unsafe { *x.get_unchecked(r * n_in + k) };
            for p in 0..P {
                for i in 0..W {
                    acc[p][r][i] += w[p][i] * xk;
                }
            }
        }
    }
    acc
}

/// Writes an `R x W` block of outputs at rows `r0..` and columns `j0..` of `z`.
#[inline(always)]
fn store_block<const R: usize, const W: usize>(
    acc: &[[f32; W]; R],
    z: &mut [f32],
    n_out: usize,
    r0: usize,
    j0: usize,
) {
    for (r, a) in acc.iter().enumerate() {
        let start = (r0 + r) * n_out + j0;
        z[start..start + W].copy_from_slice(a);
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

    /// f32 forward pass with the same summation order as [`Mlp::forward`] (bias, then
    /// increasing k), written as the plainest loops over the unpacked kernel.
    fn forward_f32_naive(mlp: &Mlp, x: &[f32]) -> Vec<f32> {
        let mut a = x.to_vec();
        for l in 0..mlp.num_layers() {
            let (n_in, n_out) = mlp.layer_dims(l);
            let (w, b) = (mlp.kernel(l), mlp.bias(l));
            let z: Vec<f32> = (0..n_out)
                .map(|j| {
                    let mut acc = b[j];
                    for k in 0..n_in {
                        acc += w[k * n_out + j] * a[k];
                    }
                    acc
                })
                .collect();
            a = if l + 1 == mlp.num_layers() { z } else { z.into_iter().map(swish).collect() };
        }
        a
    }

    #[test]
    fn forward_is_bitwise_the_naive_loop_for_every_block_shape_and_batch() {
        // 37 and 29 outputs use every column block (16 + 16 + 4 + 1, or with AVX-512 a
        // pair of 16 + 4 + 1; 16 + 8 + 4 + 1);
        // batches 1..=9 every row block and remainder.
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let mut mlp = Mlp::init(&[13, 37, 29, 5], 1.0, &mut rng).unwrap();
        for p in mlp.params_mut() {
            *p += rng.random_range(-0.3f32..0.3);
        }
        let mut ws = Workspace::new();
        for batch in 1..=9 {
            let x: Vec<f32> = (0..batch * 13).map(|_| rng.random_range(-3.0f32..3.0)).collect();
            let y = mlp.forward(&x, batch, &mut ws).to_vec();
            for r in 0..batch {
                let want = forward_f32_naive(&mlp, &x[r * 13..(r + 1) * 13]);
                assert_eq!(&y[r * 5..(r + 1) * 5], &want[..], "batch {batch} row {r}");
            }
        }
    }

    #[test]
    fn every_compiled_layer_gives_the_portable_bits() {
        let mut rng = ChaCha8Rng::seed_from_u64(12);
        // 45 columns: one pair of 16-column blocks, then 8, 4, 1; 7 columns: no pair.
        for (n_in, n_out, batch) in [(21, 45, 7), (5, 7, 6)] {
            let mlp = Mlp::init(&[n_in, n_out], 1.0, &mut rng).unwrap();
            let packed = mlp.pack_kernels();
            let x: Vec<f32> = (0..batch * n_in).map(|_| rng.random_range(-3.0f32..3.0)).collect();
            let d = Dense { kernel: &packed, bias: mlp.bias(0), x: &x, batch, n_in, n_out };
            let run = |f: &dyn Fn(&mut [f32], &mut [f32])| {
                let (mut z, mut s) = (vec![0.0; batch * n_out], vec![0.0; batch * n_out]);
                f(&mut z, &mut s);
                (z, s)
            };
            let portable = run(&|z, s| layer_portable(&d, z, Some(s)));
            assert_eq!(run(&|z, s| layer(&d, z, Some(s))), portable, "the dispatched layer");
            // The AVX-512 path's blocking (two 16-column blocks at a time while 32 columns
            // are left), compiled for this CPU: checked on any host.
            assert_eq!(run(&|z, s| layer_body::<true>(&d, z, Some(s))), portable, "paired blocks");
            #[cfg(target_arch = "x86_64")]
            {
                // Each vector path this CPU can run (a host without one cannot check it).
                if std::arch::is_x86_feature_detected!("avx2") {
                    // SAFETY: the CPU has AVX2.
                    assert_eq!(run(&|z, s| unsafe { layer_avx2(&d, z, Some(s)) }), portable, "AVX2");
                }
                if std::arch::is_x86_feature_detected!("avx512f") {
                    // SAFETY: the CPU has AVX-512F.
                    let avx512 = run(&|z, s| unsafe { layer_avx512(&d, z, Some(s)) });
                    assert_eq!(avx512, portable, "AVX-512F");
                }
            }
        }
    }

    #[test]
    fn changed_parameters_are_used_by_the_next_forward_pass() {
        let mut rng = ChaCha8Rng::seed_from_u64(13);
        let mut mlp = Mlp::init(&[3, 20, 2], 1.0, &mut rng).unwrap();
        let x = [0.5f32, -1.0, 2.0];
        let mut ws = Workspace::new();
        let before = mlp.forward(&x, 1, &mut ws).to_vec();
        let copy = mlp.clone();
        mlp.params_mut()[5] += 1.0; // a first-layer weight
        let after = mlp.forward(&x, 1, &mut ws).to_vec();
        assert_ne!(before, after);
        assert_eq!(after, forward_f32_naive(&mlp, &x));
        assert_ne!(mlp, copy);
        assert_eq!(copy.forward(&x, 1, &mut ws), &before[..]);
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
