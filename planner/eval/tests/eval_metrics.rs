//! Evaluation statistics against hand-computed values.

use pgcem_eval::metrics::{
    mean_std_band, median_iqr, quantile_sorted, success_rate, time_to_success, violation_pct,
    wilson_interval, CensoredQuartiles, Z_95,
};

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() < 1e-12
}

#[test]
fn eval_quantile_type7_interpolates_between_order_statistics() {
    // Sorted 1 1 2 3 4 5 6 9 (n = 8): h = 7p.
    let x = [1.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 9.0];
    // p = 0.25: h = 1.75 -> x1 + 0.75 (x2 - x1) = 1 + 0.75 = 1.75
    assert!(close(quantile_sorted(&x, 0.25).unwrap(), 1.75));
    // p = 0.5: h = 3.5 -> 3 + 0.5 (4 - 3) = 3.5
    assert!(close(quantile_sorted(&x, 0.5).unwrap(), 3.5));
    // p = 0.75: h = 5.25 -> 5 + 0.25 (6 - 5) = 5.25
    assert!(close(quantile_sorted(&x, 0.75).unwrap(), 5.25));
    // p = 0.9: h = 6.3 -> 6 + 0.3 (9 - 6) = 6.9
    assert!(close(quantile_sorted(&x, 0.9).unwrap(), 6.9));
    assert_eq!(quantile_sorted(&x, 0.0), Some(1.0));
    assert_eq!(quantile_sorted(&x, 1.0), Some(9.0));
    assert_eq!(quantile_sorted(&[], 0.5), None);
    assert_eq!(quantile_sorted(&x, 1.5), None);
}

#[test]
fn eval_median_iqr_sorts_and_skips_nan() {
    // Unsorted 4 1 3 2 plus a NaN: sorted 1 2 3 4, h = 3p.
    let m = median_iqr(&[4.0, f64::NAN, 1.0, 3.0, 2.0]).unwrap();
    assert_eq!(m.n, 4);
    assert!(close(m.median, 2.5)); // h = 1.5
    assert!(close(m.q1, 1.75)); // h = 0.75
    assert!(close(m.q3, 3.25)); // h = 2.25
    let single = median_iqr(&[7.0]).unwrap();
    assert_eq!((single.median, single.q1, single.q3, single.n), (7.0, 7.0, 7.0, 1));
    assert!(median_iqr(&[f64::NAN]).is_none());
    assert!(median_iqr(&[]).is_none());
}

#[test]
fn eval_wilson_interval_matches_hand_computed_values() {
    // centre = (p + z^2/2n)/(1 + z^2/n), half = z/(1 + z^2/n) sqrt(p(1-p)/n + z^2/4n^2), z = 1.95996...
    let cases = [
        (85, 100, 0.767_164_404_091_676_3, 0.906_940_147_163_433_7),
        (47, 100, 0.375_108_179_593_412_7, 0.567_111_430_299_006_3),
        (0, 10, 0.0, 0.277_532_799_862_889_2),
        (10, 10, 0.722_467_200_137_110_7, 1.0),
        (1, 3, 0.061_491_944_720_396_15, 0.792_340_399_197_952_3),
    ];
    for (k, n, lo, hi) in cases {
        let (l, h) = wilson_interval(k, n, Z_95).unwrap();
        assert!((l - lo).abs() < 1e-9 && (h - hi).abs() < 1e-9, "{k}/{n}: got ({l}, {h}), want ({lo}, {hi})");
    }
    assert!(wilson_interval(0, 0, Z_95).is_none());
    assert!(wilson_interval(3, 2, Z_95).is_none());
}

#[test]
fn eval_success_rate_with_interval() {
    let s = success_rate(3, 5).unwrap();
    assert!(close(s.rate, 0.6));
    assert!((s.ci_low - 0.230_724_281_276_012_8).abs() < 1e-9);
    assert!((s.ci_high - 0.882_379_225_767_352).abs() < 1e-9);
    assert!(success_rate(0, 0).is_none());
}

#[test]
fn eval_time_to_success_conditional_and_censored() {
    // Reached: 2, 1, 4 -> sorted 1 2 4: median 2, Q1 1.5 (h = 0.5), Q3 3 (h = 1.5).
    let t = time_to_success(&[Some(2.0), None, Some(1.0), Some(4.0), None]);
    assert_eq!((t.reached, t.n), (3, 5));
    let r = t.reached_stats.unwrap();
    assert!(close(r.median, 2.0) && close(r.q1, 1.5) && close(r.q3, 3.0));
    // Censored: 1 2 4 inf inf, h = 2 -> 4; Q1 at h = 1 -> 2; Q3 at h = 3 -> inf: beyond the end.
    assert_eq!(t.censored_median, Some(4.0));
    assert_eq!(t.censored, Some(CensoredQuartiles { median: Some(4.0), q1: Some(2.0), q3: None }));
    // All reached: the censored quartiles are the plain ones (1 2 4 8: 1.75, 3, 5).
    let all = time_to_success(&[Some(8.0), Some(1.0), Some(4.0), Some(2.0)]);
    assert_eq!(all.censored, Some(CensoredQuartiles { median: Some(3.0), q1: Some(1.75), q3: Some(5.0) }));
    // Half never reached: 1 3 inf inf, h = 1.5 -> between 3 and inf: not finite.
    let t = time_to_success(&[Some(1.0), Some(3.0), None, None]);
    assert_eq!(t.censored_median, None);
    assert!(close(t.reached_stats.unwrap().median, 2.0));
    // Nobody reached.
    let t = time_to_success(&[None, None]);
    assert_eq!((t.reached, t.reached_stats, t.censored_median), (0, None, None));
    assert_eq!(t.censored, Some(CensoredQuartiles { median: None, q1: None, q3: None }));
    assert_eq!(time_to_success(&[]).censored, None);
}

#[test]
fn eval_mean_std_band_holds_last_value_of_short_traces() {
    let a = [1.0, 2.0, 3.0];
    let b = [3.0, 4.0];
    let band = mean_std_band(&[&a, &b, &[]]);
    // i = 0: 1, 3 -> mean 2, sample std sqrt(2); i = 1: 2, 4 -> 3, sqrt(2);
    // i = 2: 3 and b's held 4 -> 3.5, sqrt(0.5).
    assert_eq!(band.mean.len(), 3);
    let want_mean = [2.0, 3.0, 3.5];
    let want_std = [2f64.sqrt(), 2f64.sqrt(), 0.5f64.sqrt()];
    for i in 0..3 {
        assert!(close(band.mean[i], want_mean[i]), "mean[{i}] = {}", band.mean[i]);
        assert!(close(band.std[i], want_std[i]), "std[{i}] = {}", band.std[i]);
    }
    let one = mean_std_band(&[&a]);
    assert_eq!(one.std, vec![0.0; 3]);
    assert!(mean_std_band(&[]).mean.is_empty());
}

#[test]
fn eval_violation_pct_counts_steps_outside_the_workspace() {
    // 3 violating steps of 8: 37.5 %; none, all, and an episode without steps.
    assert!(close(violation_pct(3, 8), 37.5));
    assert_eq!(violation_pct(0, 500), 0.0);
    assert_eq!(violation_pct(500, 500), 100.0);
    assert_eq!(violation_pct(0, 0), 0.0);
    // The table's "median % of steps" over four episodes 0, 0, 37.5, 100:
    // median (0 + 37.5) / 2 = 18.75, Q1 at h = 0.75 -> 0, Q3 at h = 2.25 -> 37.5 + 0.25 * 62.5 = 53.125.
    let m = median_iqr(&[violation_pct(0, 8), violation_pct(8, 8), violation_pct(3, 8), violation_pct(0, 8)])
        .unwrap();
    assert!(close(m.median, 18.75) && close(m.q1, 0.0) && close(m.q3, 53.125), "{m:?}");
}
