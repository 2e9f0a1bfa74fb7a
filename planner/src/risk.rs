//! Risk aggregators A: R^D -> R of Section III-D, Eqs. (15)-(18).
//!
//! They combine the D per-domain values Y of one candidate (its cost J or its
//! violation C) into one number. Inputs are finite or +inf (a diverged rollout);
//! no aggregator turns +inf into NaN: any +inf input makes the average, the
//! worst case, CVaR and the exponential weighting +inf. An empty input (every
//! domain lost) aggregates to +inf: nothing is known about that candidate.

/// One of the strategies of Section III-D.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum RiskAggregator {
    /// A single nominal domain: its value (the first one when given several).
    Nominal,
    /// Eq. (15).
    Average,
    /// Eq. (16).
    WorstCase,
    /// Eq. (17) with beta in [0, 1).
    Cvar { beta: f64 },
    /// Eq. (18) with temperature alpha >= 0.
    ExpWeight { alpha: f64 },
}

impl RiskAggregator {
    /// A(Y) for the D values `y`.
    pub fn aggregate(&self, y: &[f64]) -> f64 {
        if y.is_empty() {
            return f64::INFINITY;
        }
        match *self {
            RiskAggregator::Nominal => y[0],
            RiskAggregator::Average => average(y),
            RiskAggregator::WorstCase => worst_case(y),
            RiskAggregator::Cvar { beta } => cvar(y, beta),
            RiskAggregator::ExpWeight { alpha } => exp_weight(y, alpha),
        }
    }
}

/// Eq. (15): expected value over the domains, (1/D) sum_d Y_d.
pub fn average(y: &[f64]) -> f64 {
    y.iter().sum::<f64>() / y.len() as f64
}

/// Eq. (16): worst case, max_d Y_d.
pub fn worst_case(y: &[f64]) -> f64 {
    y.iter().copied().fold(f64::NEG_INFINITY, f64::max)
}

/// Eq. (17): CVaR_beta(Y) = inf_z E_d[ z + max(Y_d - z, 0) / (1 - beta) ], exact for
/// the uniform distribution over the D values.
///
/// The objective is convex and piecewise linear in z with kinks at the Y_d; its
/// slope is 1 - 1/(1 - beta) <= 0 left of min Y and 1 right of max Y, so the
/// infimum is attained at one of the Y_d: it is evaluated at each of them
/// (O(D^2), D <= 16, no allocation). `beta` must lie in [0, 1).
pub fn cvar(y: &[f64], beta: f64) -> f64 {
    if y.contains(&f64::INFINITY) {
        // The (1 - beta) > 0 tail always holds the largest value.
        return f64::INFINITY;
    }
    let scale = 1.0 / (y.len() as f64 * (1.0 - beta));
    y.iter()
        .map(|&z| z + scale * y.iter().map(|&v| (v - z).max(0.0)).sum::<f64>())
        .fold(f64::INFINITY, f64::min)
}

/// CVaR_beta by the sorted-tail formula: the mean of the worst (1 - beta) share of
/// the D equally likely values, the boundary value taken fractionally.
/// Equal to Eq. (17) (see [`cvar`]); kept as its independent cross-check.
pub fn cvar_sorted_tail(y: &[f64], beta: f64) -> f64 {
    let mut sorted = y.to_vec();
    sorted.sort_by(|a, b| b.total_cmp(a));
    let d = sorted.len() as f64;
    let tail = 1.0 - beta;
    let mut remaining = tail;
    let mut acc = 0.0;
    for v in sorted {
        if remaining <= 0.0 {
            break;
        }
        let w = remaining.min(1.0 / d);
        acc += w * v;
        remaining -= w;
    }
    acc / tail
}

/// Eq. (18): sum_d w_d Y_d with w_d = exp(alpha Y_d) / sum_j exp(alpha Y_j).
///
/// Computed as exp(alpha (Y_d - max Y)) so no exponential overflows; alpha = 0 is
/// the average; any +inf value gets all the weight (result +inf). `alpha` >= 0.
pub fn exp_weight(y: &[f64], alpha: f64) -> f64 {
    let max = worst_case(y);
    if max == f64::INFINITY {
        return f64::INFINITY;
    }
    if alpha == 0.0 {
        return average(y);
    }
    let (mut num, mut den) = (0.0, 0.0);
    for &v in y {
        let w = (alpha * (v - max)).exp();
        num += w * v;
        den += w;
    }
    // den >= 1: the maximum's own weight is exp(0).
    num / den
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    const Y: [f64; 4] = [1.0, 2.0, 3.0, 4.0];

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() <= 1e-9 * (1.0 + a.abs().max(b.abs()))
    }

    #[test]
    fn hand_computed_average_and_worst_case() {
        assert_eq!(average(&Y), 2.5);
        assert_eq!(worst_case(&Y), 4.0);
        assert_eq!(worst_case(&[-3.0, -1.0]), -1.0);
        assert_eq!(RiskAggregator::Nominal.aggregate(&[7.0]), 7.0);
    }

    #[test]
    fn hand_computed_cvar() {
        // beta = 0.5: mean of the worst half {3, 4}.
        assert!(close(cvar(&Y, 0.5), 3.5));
        // beta = 0.75: the worst quarter is {4}.
        assert!(close(cvar(&Y, 0.75), 4.0));
        // beta = 0.6: tail mass 0.4 = 0.25 of "4" + 0.15 of "3": (1 + 0.45) / 0.4.
        assert!(close(cvar(&Y, 0.6), 3.625));
        // beta = 0: the average.
        assert!(close(cvar(&Y, 0.0), 2.5));
        // Order of the values does not matter.
        assert!(close(cvar(&[4.0, 1.0, 3.0, 2.0], 0.6), 3.625));
        for beta in [0.0, 0.5, 0.6, 0.75, 0.9] {
            assert!(close(cvar_sorted_tail(&Y, beta), cvar(&Y, beta)), "beta {beta}");
        }
    }

    #[test]
    fn hand_computed_exp_weight() {
        // alpha = ln 3 on {0, 1}: weights 1/4, 3/4.
        assert!(close(exp_weight(&[0.0, 1.0], 3f64.ln()), 0.75));
        assert_eq!(exp_weight(&Y, 0.0), 2.5);
        // Huge values and a huge alpha do not overflow.
        assert!(close(exp_weight(&[1e300, 1e300], 10.0), 1e300));
        assert!(close(exp_weight(&[0.0, 1000.0], 50.0), 1000.0));
    }

    #[test]
    fn infinite_inputs_give_infinity_never_nan() {
        let y = [1.0, f64::INFINITY, 2.0];
        let aggs = [
            RiskAggregator::Nominal,
            RiskAggregator::Average,
            RiskAggregator::WorstCase,
            RiskAggregator::Cvar { beta: 0.0 },
            RiskAggregator::Cvar { beta: 0.9 },
            RiskAggregator::ExpWeight { alpha: 0.0 },
            RiskAggregator::ExpWeight { alpha: 3.0 },
        ];
        for a in aggs {
            let v = a.aggregate(&[f64::INFINITY; 3]);
            assert_eq!(v, f64::INFINITY, "{a:?} all inf");
            if a != RiskAggregator::Nominal {
                assert_eq!(a.aggregate(&y), f64::INFINITY, "{a:?} one inf");
            }
            assert_eq!(a.aggregate(&[]), f64::INFINITY, "{a:?} empty");
        }
        assert_eq!(RiskAggregator::Nominal.aggregate(&y), 1.0);
    }

    fn values() -> impl Strategy<Value = Vec<f64>> {
        prop::collection::vec(0.0f64..1000.0, 1..=16)
    }

    proptest! {
        #[test]
        fn average_le_cvar_le_worst(y in values(), beta in 0.0f64..0.999) {
            let c = cvar(&y, beta);
            let tol = 1e-9 * (1.0 + worst_case(&y));
            prop_assert!(average(&y) <= c + tol);
            prop_assert!(c <= worst_case(&y) + tol);
        }

        #[test]
        fn cvar_at_beta_zero_is_average(y in values()) {
            prop_assert!(close(cvar(&y, 0.0), average(&y)));
        }

        #[test]
        fn cvar_candidates_agree_with_sorted_tail(y in values(), beta in 0.0f64..0.999) {
            let (a, b) = (cvar(&y, beta), cvar_sorted_tail(&y, beta));
            prop_assert!((a - b).abs() <= 1e-7 * (1.0 + a.abs()), "{} vs {}", a, b);
        }

        #[test]
        fn cvar_tends_to_worst_case(y in values()) {
            // With beta > 1 - 1/D the tail is the maximum alone.
            let beta = 1.0 - 0.5 / y.len() as f64;
            prop_assert!(close(cvar(&y, beta), worst_case(&y)));
        }

        #[test]
        fn exp_weight_limits(y in values()) {
            let avg = average(&y);
            let max = worst_case(&y);
            let spread = max - y.iter().copied().fold(f64::INFINITY, f64::min);
            prop_assert!((exp_weight(&y, 1e-12) - avg).abs() <= 1e-6 * (1.0 + avg));
            prop_assert!((exp_weight(&y, 1e9) - max).abs() <= 1e-6 * (1.0 + spread));
            let mid = exp_weight(&y, 0.01);
            prop_assert!(avg - 1e-9 <= mid && mid <= max + 1e-9);
        }

        #[test]
        fn exp_weight_is_monotone_in_alpha(y in values(), a in 0.0f64..1.0, b in 0.0f64..1.0) {
            let (lo, hi) = if a <= b { (a, b) } else { (b, a) };
            prop_assert!(exp_weight(&y, lo) <= exp_weight(&y, hi) + 1e-9 * (1.0 + worst_case(&y)));
        }
    }
}
