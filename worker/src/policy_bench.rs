//! Timing of batched prior inference, for `pgcem bench-policy` (beside the prior, not
//! part of it: its results are durations, which tests do not assert).

use crate::policy::Prior;
use std::time::Instant;

/// Median wall-clock seconds of one `prior.eval_batch` call on `batch` rows, over
/// `reps` timed calls (after one untimed warm-up call that sizes the scratch).
/// Observations are a fixed deterministic pattern in [-1, 1].
pub fn time_inference(prior: &dyn Prior, batch: usize, reps: usize) -> f64 {
    let d = prior.obs_dim();
    let obs: Vec<f32> = (0..batch * d).map(|i| ((i * 7919 % 2003) as f32 / 1001.5) - 1.0).collect();
    // Room for any action dimension up to 64 per row.
    let (mut mean, mut inv_var) = (vec![0.0f32; batch * 64], vec![0.0f32; batch * 64]);
    prior.eval_batch(&obs, batch, &mut mean, &mut inv_var);
    let mut times: Vec<f64> = (0..reps.max(1))
        .map(|_| {
            let t = Instant::now();
            prior.eval_batch(std::hint::black_box(&obs), batch, &mut mean, &mut inv_var);
            std::hint::black_box(&mean);
            t.elapsed().as_secs_f64()
        })
        .collect();
    times.sort_by(f64::total_cmp);
    times[times.len() / 2]
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::policy::gaussian::{GaussianPolicy, HeadConfig, ObsNormaliser};
    use crate::policy::mlp::Mlp;
    use rand::SeedableRng;

    #[test]
    fn time_inference_reports_a_positive_median() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
        let mlp = Mlp::init(&[48, 64, 64, 64, 64, 14], 1.0, &mut rng).unwrap();
        let p = GaussianPolicy::new(mlp, ObsNormaliser::identity(48), HeadConfig::new(7)).unwrap();
        let t = time_inference(&p, 96, 21);
        // Only that it measured something: how fast is the benchmarks' business.
        assert!(t.is_finite() && t > 0.0, "median {t} s");
        eprintln!("policy 4x64, batch 96: {:.1} us per call", t * 1e6);
    }
}
