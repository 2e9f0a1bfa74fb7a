//! Generalised advantage estimation with termination / truncation handling.

use super::env::Done;

/// GAE (Schulman et al. 2016, Eq. (16)) over a time-major rollout of `n_envs`:
/// `delta_t = r_t + gamma * V_next_t - V(s_t)`,
/// `A_t = delta_t + gamma * lambda * c_t * A_{t+1}` with `c_t = 0` where the
/// transition ended its episode (`done[t] != Running`) and `A_T = 0`; returns
/// (value targets) `R_t = A_t + V(s_t)`.
///
/// `next_values[t]` is the bootstrap for the state after transition `t`: `V(s_{t+1})`
/// while the episode runs, `V(final obs)` on truncation and 0 on termination.
/// All slices are `T x n_envs`.
#[allow(clippy::too_many_arguments)]
pub fn gae(
    rewards: &[f32],
    values: &[f32],
    next_values: &[f32],
    done: &[Done],
    n_envs: usize,
    gamma: f32,
    lambda: f32,
    advantages: &mut [f32],
    returns: &mut [f32],
) {
    let steps = rewards.len() / n_envs;
    for e in 0..n_envs {
        let mut acc = 0.0f32;
        for t in (0..steps).rev() {
            let i = t * n_envs + e;
            let cont = if done[i].is_done() { 0.0 } else { 1.0 };
            let delta = rewards[i] + gamma * next_values[i] - values[i];
            acc = delta + gamma * lambda * cont * acc;
            advantages[i] = acc;
            returns[i] = acc + values[i];
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matches_hand_computed_advantages() {
        // One env, three steps: running, truncated (bootstrap 10), running.
        let r = [1.0, 2.0, 3.0];
        let v = [0.5, 1.0, 1.5];
        let nv = [1.0, 10.0, 4.0];
        let d = [Done::Running, Done::Truncated, Done::Running];
        let (g, l) = (0.9f32, 0.5f32);
        let (mut a, mut ret) = ([0.0; 3], [0.0; 3]);
        gae(&r, &v, &nv, &d, 1, g, l, &mut a, &mut ret);
        let d2 = 3.0 + 0.9 * 4.0 - 1.5; // 5.1
        let d1 = 2.0 + 0.9 * 10.0 - 1.0; // 10.0, episode ends: no carry from t = 2
        let d0 = 1.0 + 0.9 * 1.0 - 0.5; // 1.4
        let expect = [d0 + 0.45 * d1, d1, d2];
        for i in 0..3 {
            assert!((a[i] - expect[i]).abs() < 1e-5, "A[{i}] = {} != {}", a[i], expect[i]);
            assert!((ret[i] - (expect[i] + v[i])).abs() < 1e-5);
        }
        // Two envs interleaved (time-major) give each env's own result; termination
        // stops the carry like truncation (its bootstrap is 0 by the caller).
        let r2 = [1.0, 0.0, 1.0, 0.0];
        let v2 = [0.0; 4];
        let nv2 = [0.0; 4];
        let d2s = [Done::Running, Done::Running, Done::Terminated, Done::Running];
        let (mut a2, mut ret2) = ([0.0; 4], [0.0; 4]);
        gae(&r2, &v2, &nv2, &d2s, 2, 1.0, 1.0, &mut a2, &mut ret2);
        assert_eq!(a2, [2.0, 0.0, 1.0, 0.0]);
    }
}
