//! Running observation statistics (mean and variance over everything seen).

use pgcem_worker::policy::gaussian::{ObsNormaliser, OBS_CLIP, OBS_STD_MIN};

/// Per-dimension running mean and variance in f64, merged batch by batch with
/// Chan et al.'s parallel update (exact for any batch split).
#[derive(Debug, Clone, PartialEq)]
pub struct RunningStats {
    pub count: f64,
    pub mean: Vec<f64>,
    /// Sum of squared deviations from the mean.
    pub m2: Vec<f64>,
}

impl RunningStats {
    pub fn new(dim: usize) -> Self {
        Self { count: 0.0, mean: vec![0.0; dim], m2: vec![0.0; dim] }
    }

    pub fn dim(&self) -> usize {
        self.mean.len()
    }

    /// Adds `x.len() / dim` rows.
    pub fn update(&mut self, x: &[f32]) {
        let d = self.dim();
        let n = (x.len() / d) as f64;
        if n == 0.0 {
            return;
        }
        for i in 0..d {
            let (mut s, mut ss) = (0.0f64, 0.0f64);
            for row in x.chunks_exact(d) {
                s += row[i] as f64;
            }
            let bm = s / n;
            for row in x.chunks_exact(d) {
                let e = row[i] as f64 - bm;
                ss += e * e;
            }
            let total = self.count + n;
            let delta = bm - self.mean[i];
            self.mean[i] += delta * n / total;
            self.m2[i] += ss + delta * delta * self.count * n / total;
        }
        self.count += n;
    }

    /// Population variance (1 before any data).
    pub fn var(&self) -> Vec<f64> {
        if self.count == 0.0 {
            return vec![1.0; self.dim()];
        }
        self.m2.iter().map(|m| m / self.count).collect()
    }

    /// The frozen f32 normaliser for the policy file.
    pub fn normaliser(&self) -> ObsNormaliser {
        let mean = self.mean.iter().map(|&m| m as f32).collect();
        let var = self.var().iter().map(|&v| v as f32).collect();
        ObsNormaliser::new(mean, var, OBS_STD_MIN, OBS_CLIP).expect("running statistics are finite")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn batched_updates_match_the_direct_formulas() {
        // Column 0: 1,2,3,4,10 -> mean 4, population var = (9+4+1+0+36)/5 = 10.
        let rows = [1.0, 5.0, 2.0, 5.0, 3.0, 5.0, 4.0, 5.0, 10.0, 5.0f32];
        let mut s = RunningStats::new(2);
        s.update(&rows[..4]);
        s.update(&rows[4..]);
        assert_eq!(s.count, 5.0);
        assert!((s.mean[0] - 4.0).abs() < 1e-12 && (s.var()[0] - 10.0).abs() < 1e-12);
        assert!((s.mean[1] - 5.0).abs() < 1e-12 && s.var()[1].abs() < 1e-12);
        assert_eq!(RunningStats::new(3).var(), vec![1.0; 3]);
    }
}
