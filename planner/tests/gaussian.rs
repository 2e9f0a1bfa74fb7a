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
