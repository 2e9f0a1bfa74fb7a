//! The sampling distribution N(mean, diag(std^2)) over a T x m sequence.
//!
//! Why diagonal: Algorithms 1 and 2 set Sigma <- cov(elites), but with T = 25
//! steps and m = 7 joints the sequence has 175 dimensions while only
//! floor(zeta N) = 8 elites inform it. Their sample covariance has rank <= 7: it
//! is singular, sampling from it would explore a 7-dimensional slice only, and it
//! cannot be inverted or factorised stably. Keeping each coordinate's variance
//! (as hydrax's CEM does) needs only 8 samples per estimate and stays positive
//! once clamped to [sigma_min, sigma_max].

use rand::Rng;
use rand_distr::StandardNormal;

/// What a warm start puts in the new last step of the shifted mean.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TailFill {
    /// Zero-order hold: repeat the previous last step (raw controls).
    Hold,
    /// Zeros (residuals: fall back to the prior's own action).
    Zero,
}

/// Mean and standard deviations given to [`DiagonalGaussian::restore`] whose lengths do
/// not fit the distribution.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
#[error("the distribution has {expected} values per sequence, the given mean {mean} and std {std}")]
pub struct LengthMismatch {
    pub expected: usize,
    pub mean: usize,
    pub std: usize,
}

/// Diagonal Gaussian over `horizon` steps of `dim` coordinates, step-major.
#[derive(Clone, Debug, PartialEq)]
pub struct DiagonalGaussian {
    horizon: usize,
    dim: usize,
    mean: Vec<f64>,
    std: Vec<f64>,
}

impl DiagonalGaussian {
    /// Zero mean, every standard deviation `sigma`.
    pub fn new(horizon: usize, dim: usize, sigma: f64) -> Self {
        Self { horizon, dim, mean: vec![0.0; horizon * dim], std: vec![sigma; horizon * dim] }
    }

    /// Back to zero mean and std `sigma`.
    pub fn reset(&mut self, sigma: f64) {
        self.mean.fill(0.0);
        self.std.fill(sigma);
    }

    /// Sets mean and standard deviations (e.g. from a log); both must have [`Self::len`] values.
    pub fn restore(&mut self, mean: &[f64], std: &[f64]) -> Result<(), LengthMismatch> {
        if mean.len() != self.len() || std.len() != self.len() {
            return Err(LengthMismatch { expected: self.len(), mean: mean.len(), std: std.len() });
        }
        self.mean.copy_from_slice(mean);
        self.std.copy_from_slice(std);
        Ok(())
    }

    /// Every standard deviation set to `sigma`, the mean kept.
    pub fn set_std(&mut self, sigma: f64) {
        self.std.fill(sigma);
    }

    /// Length of one sample: horizon x dim.
    pub fn len(&self) -> usize {
        self.mean.len()
    }

    pub fn is_empty(&self) -> bool {
        self.mean.is_empty()
    }

    pub fn mean(&self) -> &[f64] {
        &self.mean
    }

    pub fn std(&self) -> &[f64] {
        &self.std
    }

    /// Mean of step `t` (dim values).
    pub fn mean_step(&self, t: usize) -> &[f64] {
        &self.mean[t * self.dim..(t + 1) * self.dim]
    }

    /// Average standard deviation over all coordinates.
    pub fn mean_std(&self) -> f64 {
        if self.std.is_empty() {
            0.0
        } else {
            self.std.iter().sum::<f64>() / self.std.len() as f64
        }
    }

    /// Draws one sequence into `out` (length [`Self::len`]): mean + std * z, with
    /// every std replaced by `explore_sigma` when given, each value clipped to
    /// [-limit, limit].
    pub fn sample_into<R: Rng + ?Sized>(
        &self,
        rng: &mut R,
        explore_sigma: Option<f64>,
        limit: f64,
        out: &mut [f32],
    ) {
        for ((o, &m), &s) in out.iter_mut().zip(&self.mean).zip(&self.std) {
            let z: f64 = rng.sample(StandardNormal);
            let sigma = explore_sigma.unwrap_or(s);
            *o = (m + sigma * z).clamp(-limit, limit) as f32;
        }
    }

    /// Algorithm 1 lines 11-12 (Algorithm 2 lines 13-14) with a diagonal Sigma:
    /// mean <- mean of the elites, std <- their per-coordinate standard deviation
    /// (population form, divided by the elite count) clamped to [sigma_min, sigma_max].
    /// `samples` holds sequences of [`Self::len`] values back to back. With no
    /// elites the distribution is left as it is.
    pub fn fit_elites(&mut self, samples: &[f32], elites: &[usize], sigma_min: f64, sigma_max: f64) {
        if elites.is_empty() {
            return;
        }
        let len = self.len();
        let inv = 1.0 / elites.len() as f64;
        self.mean.fill(0.0);
        for &e in elites {
            for (m, &v) in self.mean.iter_mut().zip(&samples[e * len..(e + 1) * len]) {
                *m += f64::from(v) * inv;
            }
        }
        self.std.fill(0.0);
        for &e in elites {
            for ((s, &m), &v) in self.std.iter_mut().zip(&self.mean).zip(&samples[e * len..(e + 1) * len]) {
                let d = f64::from(v) - m;
                *s += d * d * inv;
            }
        }
        for s in &mut self.std {
            *s = s.sqrt().clamp(sigma_min, sigma_max);
        }
    }

    /// Warm start for the next control step: drops the first `steps` steps, moves
    /// the rest forward and fills the freed tail (mean by `tail`, std `tail_sigma`).
    pub fn shift(&mut self, steps: usize, tail: TailFill, tail_sigma: f64) {
        let steps = steps.min(self.horizon);
        if steps == 0 || self.dim == 0 {
            return;
        }
        let (len, dim) = (self.len(), self.dim);
        let cut = steps * dim;
        self.mean.copy_within(cut.., 0);
        self.std.copy_within(cut.., 0);
        let keep = len - cut;
        if tail == TailFill::Hold && keep >= dim {
            for start in (keep..len).step_by(dim) {
                self.mean.copy_within(keep - dim..keep, start);
            }
        } else {
            // Zero tail, or Hold with nothing left to hold.
            self.mean[keep..].fill(0.0);
        }
        self.std[keep..].fill(tail_sigma);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn fit_elites_hand_computed() {
        // Three sequences of 2 steps x 1 coordinate.
        let samples = [1.0f32, 0.0, 3.0, 2.0, 100.0, -100.0];
        let mut g = DiagonalGaussian::new(2, 1, 0.5);
        g.fit_elites(&samples, &[0, 1], 0.01, 10.0);
        assert_eq!(g.mean(), &[2.0, 1.0]);
        assert_eq!(g.std(), &[1.0, 1.0]); // population std of {1,3} and {0,2}
        g.fit_elites(&samples, &[2], 0.01, 10.0);
        assert_eq!(g.mean(), &[100.0, -100.0]);
        assert_eq!(g.std(), &[0.01, 0.01], "one elite: std clamped up to sigma_min");
        g.fit_elites(&samples, &[0, 2], 0.01, 10.0);
        assert_eq!(g.std(), &[10.0, 10.0], "clamped down to sigma_max");
        let before = g.clone();
        g.fit_elites(&samples, &[], 0.01, 10.0);
        assert_eq!(g, before);
    }

    #[test]
    fn shift_moves_forward_and_fills_tail() {
        let mut g = DiagonalGaussian::new(3, 2, 0.1);
        g.mean.copy_from_slice(&[1.0, 2.0, 3.0, 4.0, 5.0, 6.0]);
        g.std.copy_from_slice(&[0.2, 0.2, 0.3, 0.3, 0.4, 0.4]);
        let mut h = g.clone();
        h.shift(1, TailFill::Hold, 0.1);
        assert_eq!(h.mean(), &[3.0, 4.0, 5.0, 6.0, 5.0, 6.0]);
        assert_eq!(h.std(), &[0.3, 0.3, 0.4, 0.4, 0.1, 0.1]);
        let mut z = g.clone();
        z.shift(2, TailFill::Zero, 0.1);
        assert_eq!(z.mean(), &[5.0, 6.0, 0.0, 0.0, 0.0, 0.0]);
        let mut all = g.clone();
        all.shift(10, TailFill::Hold, 0.1);
        assert_eq!(all.mean(), &[0.0; 6]);
        assert_eq!(all.std(), &[0.1; 6]);
    }

    #[test]
    fn samples_follow_mean_std_and_clip() {
        let mut g = DiagonalGaussian::new(1, 2, 0.5);
        g.mean.copy_from_slice(&[0.3, 0.9]);
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let mut out = [0.0f32; 2];
        let (mut sum, mut sq, mut max) = (0.0, 0.0, f32::MIN);
        let n = 20_000;
        for _ in 0..n {
            g.sample_into(&mut rng, None, 1.0, &mut out);
            sum += f64::from(out[0]);
            sq += f64::from(out[0]).powi(2);
            max = max.max(out[1]);
        }
        let mean = sum / n as f64;
        let std = (sq / n as f64 - mean * mean).sqrt();
        assert!((mean - 0.3).abs() < 0.02, "mean {mean}");
        // Clipping at +-1 trims N(0.3, 0.5) a little: std slightly below 0.5.
        assert!((0.44..0.5).contains(&std), "std {std}");
        assert_eq!(max, 1.0, "clipped at the limit");
        let mut e = [0.0f32; 2];
        g.sample_into(&mut rng, Some(0.0), 1.0, &mut e);
        assert_eq!(e, [0.3, 0.9], "explore sigma replaces std");
    }
}
