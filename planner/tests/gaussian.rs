//! The sampling distribution's setters, against hand-made values: what a warm start
//! restored from a log and `reset_sigma` rely on.

use pgcem_planner::controller::{DiagonalGaussian, LengthMismatch};

#[test]
fn restore_sets_the_mean_and_std_it_is_given() {
    let mut g = DiagonalGaussian::new(2, 2, 0.3);
    g.restore(&[1.0, -2.0, 3.0, 0.5], &[0.1, 0.2, 0.3, 0.4]).unwrap();
    assert_eq!(g.mean(), &[1.0, -2.0, 3.0, 0.5]);
    assert_eq!(g.std(), &[0.1, 0.2, 0.3, 0.4]);
}

#[test]
fn restore_refuses_a_mean_or_a_std_of_another_length_and_keeps_the_distribution() {
    let mut g = DiagonalGaussian::new(2, 2, 0.3);
    let before = g.clone();
    // The mean alone, the std alone, and both of the wrong length.
    for (mean, std) in [(3, 4), (4, 5), (1, 7)] {
        let e = g.restore(&vec![1.0; mean], &vec![0.5; std]).unwrap_err();
        assert_eq!(e, LengthMismatch { expected: 4, mean, std });
        assert_eq!(g, before, "a refused restore changes nothing");
    }
}

#[test]
fn set_std_resets_every_deviation_and_keeps_the_mean() {
    let mut g = DiagonalGaussian::new(1, 3, 0.3);
    g.restore(&[0.5, -0.5, 1.0], &[0.01, 0.02, 0.03]).unwrap();
    g.set_std(0.7);
    assert_eq!(g.std(), &[0.7, 0.7, 0.7]);
    assert_eq!(g.mean(), &[0.5, -0.5, 1.0]);
}

#[test]
fn a_distribution_over_no_step_is_empty() {
    assert!(DiagonalGaussian::new(0, 7, 0.3).is_empty());
    assert!(!DiagonalGaussian::new(1, 7, 0.3).is_empty());
    assert_eq!(DiagonalGaussian::new(0, 7, 0.3).mean_std(), 0.0, "no deviation to average");
}

#[test]
fn mean_step_is_the_steps_block_of_the_step_major_mean() {
    // Horizon 4, 3 coordinates: step t is mean[3t..3t + 3].
    let mut g = DiagonalGaussian::new(4, 3, 0.3);
    let mean: Vec<f64> = (0..12).map(f64::from).collect();
    g.restore(&mean, &[0.3; 12]).unwrap();
    assert_eq!(g.mean_step(0), &[0.0, 1.0, 2.0]);
    assert_eq!(g.mean_step(2), &[6.0, 7.0, 8.0]);
    assert_eq!(g.mean_step(3), &[9.0, 10.0, 11.0]);
}

#[test]
fn mean_std_is_the_average_deviation() {
    let mut g = DiagonalGaussian::new(2, 2, 0.3);
    g.restore(&[0.0; 4], &[0.1, 0.2, 0.3, 0.6]).unwrap();
    assert!((g.mean_std() - 0.3).abs() < 1e-15, "{}", g.mean_std());
}

#[test]
fn shifting_by_no_step_or_a_distribution_of_no_coordinates_changes_nothing() {
    use pgcem_planner::controller::TailFill;
    let mut g = DiagonalGaussian::new(3, 2, 0.3);
    g.restore(&[1.0, 2.0, 3.0, 4.0, 5.0, 6.0], &[0.1; 6]).unwrap();
    let before = g.clone();
    g.shift(0, TailFill::Hold, 0.9);
    assert_eq!(g, before);
    // No coordinates per step (nothing to hold): still nothing to do, and no panic.
    let mut empty = DiagonalGaussian::new(3, 0, 0.3);
    empty.shift(2, TailFill::Hold, 0.9);
    assert!(empty.is_empty());
}
