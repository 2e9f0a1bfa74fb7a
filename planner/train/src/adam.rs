//! The Adam optimiser (Kingma & Ba 2015, Algorithm 1), written by hand.

/// Adam state for one flat parameter vector.
#[derive(Debug, Clone, PartialEq)]
pub struct Adam {
    pub lr: f32,
    pub beta1: f32,
    pub beta2: f32,
    pub eps: f32,
    /// First-moment estimate.
    pub m: Vec<f32>,
    /// Second-moment estimate.
    pub v: Vec<f32>,
    /// Number of steps taken.
    pub t: u64,
}

impl Adam {
    /// Defaults beta1 = 0.9, beta2 = 0.999, eps = 1e-8.
    pub fn new(num_params: usize, lr: f32) -> Self {
        Self {
            lr,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
            m: vec![0.0; num_params],
            v: vec![0.0; num_params],
            t: 0,
        }
    }

    /// Kingma & Ba, Algorithm 1: `m = b1 m + (1 - b1) g`, `v = b2 v + (1 - b2) g^2`,
    /// `theta -= lr * m_hat / (sqrt(v_hat) + eps)` with the bias corrections
    /// `m_hat = m / (1 - b1^t)`, `v_hat = v / (1 - b2^t)`.
    pub fn step(&mut self, params: &mut [f32], grad: &[f32]) {
        assert!(params.len() == self.m.len() && grad.len() == self.m.len(), "Adam: size mismatch");
        self.t += 1;
        let c1 = 1.0 - (self.beta1 as f64).powi(self.t as i32);
        let c2 = 1.0 - (self.beta2 as f64).powi(self.t as i32);
        let (c1, c2) = (c1 as f32, c2 as f32);
        for i in 0..params.len() {
            let g = grad[i];
            self.m[i] = self.beta1 * self.m[i] + (1.0 - self.beta1) * g;
            self.v[i] = self.beta2 * self.v[i] + (1.0 - self.beta2) * g * g;
            let m_hat = self.m[i] / c1;
            let v_hat = self.v[i] / c2;
            params[i] -= self.lr * m_hat / (v_hat.sqrt() + self.eps);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn first_steps_match_hand_computation() {
        let mut adam = Adam::new(2, 0.1);
        let mut p = [1.0f32, -2.0];
        // Step 1: m_hat = g, v_hat = g^2 -> update = lr * sign(g) (up to eps).
        adam.step(&mut p, &[0.5, -4.0]);
        assert!((p[0] - 0.9).abs() < 1e-6 && (p[1] + 1.9).abs() < 1e-6);
        // Step 2 with g = (0.5, 0): m = (0.9*0.05 + 0.05, 0.9*-0.4) = (0.095, -0.36),
        // v = (0.999*0.00025 + 0.001*0.25, 0.999*0.016) = (0.00049975, 0.015984),
        // m_hat = m / 0.19, v_hat = v / 0.001999.
        adam.step(&mut p, &[0.5, 0.0]);
        let upd0 = 0.1 * (0.095 / 0.19) / ((0.00049975f64 / 0.001999).sqrt() + 1e-8);
        let upd1 = 0.1 * (-0.36 / 0.19) / ((0.015984f64 / 0.001999).sqrt() + 1e-8);
        assert!((p[0] as f64 - (0.9 - upd0)).abs() < 1e-5, "{}", p[0]);
        assert!((p[1] as f64 - (-1.9 - upd1)).abs() < 1e-5, "{}", p[1]);
    }
}
