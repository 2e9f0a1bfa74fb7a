//! The limits of Eq. (14)'s inputs: how many domains one batch's scoring takes.

use pgcem_planner::backend::{BackendError, DomainResult};
use pgcem_planner::risk::RiskAggregator;
use pgcem_planner::scoring::aggregate_domains;
use pgcem_protocol::MAX_DOMAINS;

/// `d` domains of one sample each, domain k with J = k and C = 0.
fn domains(d: usize) -> Vec<DomainResult> {
    (0..d)
        .map(|k| DomainResult {
            domain: k,
            costs: vec![k as f64],
            violations: vec![0.0],
            ..Default::default()
        })
        .collect()
}

#[test]
fn the_most_domains_a_run_may_use_are_all_aggregated() {
    let (mut j, mut c) = ([0.0], [0.0]);
    aggregate_domains(&domains(MAX_DOMAINS), 1, RiskAggregator::WorstCase, &mut j, &mut c).unwrap();
    // The worst of J = 0..=15 is the last domain's: none was left out.
    assert_eq!(j, [(MAX_DOMAINS - 1) as f64]);
    aggregate_domains(&domains(MAX_DOMAINS), 1, RiskAggregator::Average, &mut j, &mut c).unwrap();
    assert_eq!(j, [(MAX_DOMAINS - 1) as f64 / 2.0]);
}

#[test]
fn one_domain_more_than_a_run_may_use_is_a_protocol_error() {
    let (mut j, mut c) = ([0.0], [0.0]);
    let e = aggregate_domains(&domains(MAX_DOMAINS + 1), 1, RiskAggregator::WorstCase, &mut j, &mut c)
        .unwrap_err();
    let said = format!("{} domain results", MAX_DOMAINS + 1);
    assert!(matches!(&e, BackendError::Protocol(m) if m.contains(&said)), "{e}");
}

#[test]
fn eq14_separates_negative_costs_when_rho_is_lost_to_rounding() {
    use pgcem_planner::scoring::feasibility_scores;
    // J_max = -1e20: -1e20 + rho rounds to -1e20, so the offset must be the next float
    // above it (towards zero), and an infeasible sample with a tiny C still scores
    // above the feasible one.
    let j = [-1e20, -1e21];
    let c = [0.0, 1e-30];
    let mut s = [0.0; 2];
    assert_eq!(feasibility_scores(&j, &c, 1e-3, &mut s), 1);
    assert_eq!(s[0], -1e20);
    assert!(s[1] > s[0], "{s:?}");
    assert_eq!(s[1], f64::from_bits((-1e20f64).to_bits() - 1), "the next float above J_max");
}
