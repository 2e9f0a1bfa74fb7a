//! Sample statistics shared by the benchmarks, the episode summary and the
//! evaluation tables: one definition of a quantile for the whole project.

/// Quantile `p` in [0, 1] of ascending `sorted`, by linear interpolation between
/// order statistics (Hyndman and Fan's type 7, R's and NumPy's default).
/// `None` for an empty slice or `p` outside [0, 1].
pub fn quantile_sorted(sorted: &[f64], p: f64) -> Option<f64> {
    if sorted.is_empty() || !(0.0..=1.0).contains(&p) {
        return None;
    }
    let h = (sorted.len() - 1) as f64 * p;
    let lo = h.floor() as usize;
    let hi = (lo + 1).min(sorted.len() - 1);
    let frac = h - lo as f64;
    if frac == 0.0 || sorted[lo] == sorted[hi] {
        // Avoids inf - inf when the neighbour is infinite (or both are).
        return Some(sorted[lo]);
    }
    Some(sorted[lo] + frac * (sorted[hi] - sorted[lo]))
}

/// Ascending copy of `values` (total order: NaN last).
pub fn sorted(values: &[f64]) -> Vec<f64> {
    let mut v = values.to_vec();
    v.sort_by(f64::total_cmp);
    v
}

/// Median of `values` (the mean of the two middle values for an even count);
/// NaN for no values.
pub fn median(values: &[f64]) -> f64 {
    quantile_sorted(&sorted(values), 0.5).unwrap_or(f64::NAN)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_by_hand() {
        assert_eq!(median(&[3.0, 1.0, 2.0]), 2.0);
        assert_eq!(median(&[4.0, 1.0, 3.0, 2.0]), 2.5);
        assert_eq!(median(&[5.0]), 5.0);
        assert!(median(&[]).is_nan());
        // Diverged samples (J = +inf) in the middle: no inf - inf.
        assert_eq!(median(&[f64::INFINITY, 1.0, f64::INFINITY, 2.0]), f64::INFINITY);
        assert_eq!(median(&[f64::INFINITY, f64::INFINITY]), f64::INFINITY);
        assert_eq!(median(&[1.0, f64::INFINITY]), f64::INFINITY);
        // (n - 1) p = 3 * 0.9 = 2.7: 30 + 0.7 * (40 - 30).
        assert_eq!(quantile_sorted(&[10.0, 20.0, 30.0, 40.0], 0.9), Some(37.0));
        assert_eq!(quantile_sorted(&[1.0, f64::INFINITY], 1.0), Some(f64::INFINITY));
        assert_eq!(quantile_sorted(&[1.0], 1.5), None);
    }
}
