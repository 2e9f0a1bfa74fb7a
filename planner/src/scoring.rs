//! From per-domain rollout results to one score per candidate, and the elite set.
//!
//! 1. [`aggregate_domains`]: J and C of every sample combined across the domains
//!    that answered, each with the risk aggregator of Section III-D.
//! 2. [`Scoring::score`]: S = J (plain CEM) or the feasibility-aware score of
//!    Eq. (14) ([`feasibility_scores`]).
//! 3. [`select_elites`]: the floor(zeta N) lowest scores.
//!
//! A sample is *feasible* when its aggregated C is 0 and its J is finite. J = +inf
//! marks a diverged rollout: such a sample scores +inf whatever its C. NaN never
//! appears in a score: a NaN coming from a backend is read as +inf.

use std::cmp::Ordering;

use pgcem_protocol::MAX_DOMAINS;

use crate::backend::{BackendError, DomainResult};
use crate::risk::RiskAggregator;

/// How candidates are ranked.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Scoring {
    /// S = J: constraints are ignored (Algorithms 1 and 2 as printed).
    Cost,
    /// Eq. (14) with margin rho > 0.
    Feasibility { rho: f64 },
}

impl Scoring {
    /// Writes S for every sample into `out` and returns the number of feasible samples.
    pub fn score(&self, j: &[f64], c: &[f64], out: &mut [f64]) -> usize {
        match *self {
            Scoring::Cost => {
                for (s, &jv) in out.iter_mut().zip(j) {
                    *s = jv;
                }
                j.iter().zip(c).filter(|(jv, cv)| is_feasible(**jv, **cv)).count()
            }
            Scoring::Feasibility { rho } => feasibility_scores(j, c, rho, out),
        }
    }
}

/// C = 0 (no violation in any step of any domain, as aggregated) and a finite cost.
pub fn is_feasible(j: f64, c: f64) -> bool {
    c <= 0.0 && j.is_finite()
}

/// Reads a backend value; NaN (which a backend must not send) counts as divergence.
fn sanitized(v: f64) -> f64 {
    if v.is_nan() {
        f64::INFINITY
    } else {
        v
    }
}

/// Combines the per-domain J and C of each of the `n` samples with `risk`
/// (J and C are aggregated separately, each over the domains in `results`).
///
/// Fails when a domain's vectors do not have `n` entries or more than
/// `MAX_DOMAINS` domains answered: that backend broke the protocol.
pub fn aggregate_domains(
    results: &[DomainResult],
    n: usize,
    risk: RiskAggregator,
    j_out: &mut [f64],
    c_out: &mut [f64],
) -> Result<(), BackendError> {
    if results.len() > MAX_DOMAINS {
        return Err(BackendError::Protocol(format!(
            "{} domain results for one batch (at most {MAX_DOMAINS})",
            results.len()
        )));
    }
    for r in results {
        if r.costs.len() != n || r.violations.len() != n {
            return Err(BackendError::Protocol(format!(
                "domain {} returned {} costs and {} violations for {n} samples",
                r.domain,
                r.costs.len(),
                r.violations.len()
            )));
        }
    }
    let d = results.len();
    let mut y = [0.0f64; MAX_DOMAINS];
    for i in 0..n.min(j_out.len()).min(c_out.len()) {
        for (slot, r) in y.iter_mut().zip(results) {
            *slot = sanitized(r.costs[i]);
        }
        j_out[i] = risk.aggregate(&y[..d]);
        for (slot, r) in y.iter_mut().zip(results) {
            *slot = sanitized(r.violations[i]);
        }
        c_out[i] = risk.aggregate(&y[..d]);
    }
    Ok(())
}

/// Eq. (14): S = J if C = 0, else C + J_max + rho, with J_max the largest cost
/// among the feasible samples of the batch. Returns the number of feasible samples.
///
/// Guarantees beyond the printed formula:
/// - every feasible sample scores strictly below every infeasible one, even where
///   J_max + rho rounds to J_max (the offset is then the next float above J_max);
/// - with no feasible sample, J_max is the largest finite cost of the batch (0 if
///   none): all samples are then ranked by their violation C alone, i.e. the
///   search first returns to feasibility;
/// - a sample with J = +inf (diverged) scores +inf.
///
/// Deviation from the printed formula: Eq. (14) gives every infeasible sample
/// with the same C the same score, whatever its J, so the printed ranking would
/// break such ties by sample index. [`select_elites`] breaks equal scores by J
/// (then index): infeasible samples are ranked by (C, then J). For feasible
/// samples S = J, so this changes nothing there.
pub fn feasibility_scores(j: &[f64], c: &[f64], rho: f64, out: &mut [f64]) -> usize {
    let pairs = || j.iter().copied().zip(c.iter().copied());
    let mut feasible = 0usize;
    let mut j_max_feasible = f64::NEG_INFINITY;
    let mut j_max_finite = f64::NEG_INFINITY;
    for (jv, cv) in pairs() {
        if jv.is_finite() {
            j_max_finite = j_max_finite.max(jv);
            if is_feasible(jv, cv) {
                feasible += 1;
                j_max_feasible = j_max_feasible.max(jv);
            }
        }
    }
    let j_max = if feasible > 0 {
        j_max_feasible
    } else if j_max_finite.is_finite() {
        j_max_finite
    } else {
        0.0
    };
    let offset = strictly_above(j_max + rho, j_max);
    for (s, (jv, cv)) in out.iter_mut().zip(pairs()) {
        *s = if is_feasible(jv, cv) {
            jv
        } else if jv.is_finite() {
            cv + offset
        } else {
            f64::INFINITY
        };
    }
    feasible
}

/// `candidate` if it exceeds the finite `floor`, else the next float above `floor`.
fn strictly_above(candidate: f64, floor: f64) -> f64 {
    if candidate > floor {
        return candidate;
    }
    let bits = floor.to_bits();
    if floor == 0.0 {
        f64::from_bits(1) // smallest positive subnormal, also for -0.0
    } else if floor > 0.0 {
        f64::from_bits(bits + 1)
    } else {
        f64::from_bits(bits - 1)
    }
}

/// Ascending score, equal scores by ascending cost, then by the lower sample index.
fn by_score<'a>(scores: &'a [f64], costs: &'a [f64]) -> impl Fn(&usize, &usize) -> Ordering + 'a {
    move |&a, &b| scores[a].total_cmp(&scores[b]).then(costs[a].total_cmp(&costs[b])).then(a.cmp(&b))
}

/// Algorithm 1 line 10 / Algorithm 2 line 12: the indices of the `n_elites`
/// (= floor(zeta N)) lowest scores, best first. Equal scores go to the lower cost
/// J (`costs`, one per sample: this ranks Eq. (14)'s infeasible samples of equal
/// C by J, see [`feasibility_scores`]), then to the lower index.
/// `out` is reused (no allocation once it has grown to N).
pub fn select_elites(scores: &[f64], costs: &[f64], n_elites: usize, out: &mut Vec<usize>) {
    assert_eq!(scores.len(), costs.len(), "one cost per score");
    out.clear();
    out.extend(0..scores.len());
    let k = n_elites.min(scores.len());
    if k == 0 {
        out.clear();
        return;
    }
    let cmp = by_score(scores, costs);
    if k < out.len() {
        out.select_nth_unstable_by(k - 1, &cmp);
        out.truncate(k);
    }
    out.sort_unstable_by(&cmp);
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    const INF: f64 = f64::INFINITY;

    fn domain(d: usize, costs: &[f64], violations: &[f64]) -> DomainResult {
        DomainResult {
            domain: d,
            costs: costs.to_vec(),
            violations: violations.to_vec(),
            diverged: 0,
            compute_s: 0.0,
            worker_pid: 0,
        }
    }

    #[test]
    fn eq14_hand_computed() {
        // The infeasible sample 3 has the largest finite J (20): an Eq. (14) taking
        // J_max over all finite samples instead of the feasible ones gives
        // C + 20 + 0.25 (checked once by hand: that fault makes this test fail).
        let j = [3.0, 1.0, 5.0, 20.0, INF];
        let c = [0.0, 0.5, 0.0, 2.0, INF];
        let mut s = [0.0; 5];
        let feasible = feasibility_scores(&j, &c, 0.25, &mut s);
        assert_eq!(feasible, 2);
        // J_max over feasible = 5; infeasible: C + 5 + 0.25.
        assert_eq!(s, [3.0, 5.75, 5.0, 7.25, INF]);
    }

    #[test]
    fn eq14_ties_in_violation_are_ranked_by_cost() {
        // No feasible sample; samples 0, 1 and 3 share C = 1, so Eq. (14) gives
        // them one score. They are ranked by J (4 < 7 < 9), not by index.
        let j = [9.0, 7.0, 1.0, 4.0];
        let c = [1.0, 1.0, 2.0, 1.0];
        let mut s = [0.0; 4];
        assert_eq!(feasibility_scores(&j, &c, 0.5, &mut s), 0);
        assert_eq!(s, [10.5, 10.5, 11.5, 10.5]);
        let mut elites = Vec::new();
        select_elites(&s, &j, 2, &mut elites);
        assert_eq!(elites, [3, 1]);
        select_elites(&s, &j, 4, &mut elites);
        assert_eq!(elites, [3, 1, 0, 2]);
        // Equal score and equal cost: the lower index first.
        select_elites(&[1.0, 1.0], &[2.0, 2.0], 2, &mut elites);
        assert_eq!(elites, [0, 1]);
    }

    #[test]
    fn eq14_without_feasible_samples_ranks_by_violation() {
        let j = [1.0, 9.0, 4.0];
        let c = [3.0, 1.0, 2.0];
        let mut s = [0.0; 3];
        assert_eq!(feasibility_scores(&j, &c, 0.5, &mut s), 0);
        // J_max = largest finite cost (9).
        assert_eq!(s, [12.5, 10.5, 11.5]);
        let mut elites = Vec::new();
        select_elites(&s, &j, 3, &mut elites);
        assert_eq!(elites, [1, 2, 0]);
        // Nothing finite at all: scores stay +inf, never NaN.
        feasibility_scores(&[INF, INF], &[INF, INF], 0.5, &mut s[..2]);
        assert_eq!(&s[..2], &[INF, INF]);
    }

    #[test]
    fn eq14_separates_even_when_rho_is_lost_to_rounding() {
        let j = [1e20, 0.0];
        let c = [0.0, 1e-30];
        let mut s = [0.0; 2];
        feasibility_scores(&j, &c, 1e-3, &mut s);
        assert!(s[1] > s[0], "{s:?}");
    }

    #[test]
    fn diverged_zero_violation_sample_scores_infinity() {
        let mut s = [0.0; 2];
        assert_eq!(feasibility_scores(&[INF, 1.0], &[0.0, 0.0], 0.1, &mut s), 1);
        assert_eq!(s, [INF, 1.0]);
    }

    #[test]
    fn cost_scoring_copies_j_and_counts_feasible() {
        let mut s = [0.0; 3];
        assert_eq!(Scoring::Cost.score(&[2.0, 1.0, INF], &[0.0, 1.0, INF], &mut s), 1);
        assert_eq!(s, [2.0, 1.0, INF]);
    }

    #[test]
    fn elites_hand_computed_with_ties() {
        let scores = [5.0, 1.0, 3.0, 1.0, INF, 0.5, 3.0];
        let mut e = Vec::new();
        select_elites(&scores, &scores, 4, &mut e);
        assert_eq!(e, [5, 1, 3, 2]);
        select_elites(&scores, &scores, 0, &mut e);
        assert!(e.is_empty());
        select_elites(&scores, &scores, 99, &mut e);
        assert_eq!(e, [5, 1, 3, 2, 6, 0, 4]);
    }

    #[test]
    fn domains_aggregate_per_sample() {
        let results = [
            domain(0, &[1.0, 2.0], &[0.0, 1.0]),
            domain(1, &[3.0, INF], &[0.0, 0.0]),
            domain(2, &[5.0, 4.0], &[0.0, f64::NAN]),
        ];
        let (mut j, mut c) = ([0.0; 2], [0.0; 2]);
        aggregate_domains(&results, 2, RiskAggregator::Average, &mut j, &mut c).unwrap();
        assert_eq!(j, [3.0, INF]);
        assert_eq!(c, [0.0, INF]);
        aggregate_domains(&results[..1], 2, RiskAggregator::WorstCase, &mut j, &mut c).unwrap();
        assert_eq!((j, c), ([1.0, 2.0], [0.0, 1.0]));
        let bad = [domain(0, &[1.0], &[0.0, 0.0])];
        assert!(matches!(
            aggregate_domains(&bad, 2, RiskAggregator::Average, &mut j, &mut c),
            Err(BackendError::Protocol(_))
        ));
    }

    fn batch() -> impl Strategy<Value = (Vec<f64>, Vec<f64>)> {
        (1usize..64).prop_flat_map(|n| {
            let j = prop::collection::vec(prop_oneof![9 => 0.0f64..1e6, 1 => Just(INF)], n);
            let c =
                prop::collection::vec(prop_oneof![3 => Just(0.0), 2 => 1e-9f64..100.0, 1 => Just(INF)], n);
            (j, c)
        })
    }

    proptest! {
        #[test]
        fn feasible_scores_strictly_below_infeasible((j, c) in batch(), rho in 1e-9f64..10.0) {
            let mut s = vec![0.0; j.len()];
            feasibility_scores(&j, &c, rho, &mut s);
            for a in 0..j.len() {
                prop_assert!(!s[a].is_nan());
                for b in 0..j.len() {
                    if is_feasible(j[a], c[a]) && !is_feasible(j[b], c[b]) {
                        prop_assert!(s[a] < s[b], "S[{}]={} S[{}]={}", a, s[a], b, s[b]);
                    }
                }
            }
        }

        #[test]
        fn elites_are_the_lowest_scores(
            scores in prop::collection::vec(prop_oneof![4 => 0.0f64..10.0, 1 => Just(1.0), 1 => Just(INF)], 1..100),
            zeta in 0.0f64..=1.0,
        ) {
            let n = scores.len();
            let k = (zeta * n as f64).floor() as usize;
            let mut e = Vec::new();
            select_elites(&scores, &scores, k, &mut e);
            prop_assert_eq!(e.len(), k);
            // Reference: count, for each index, how many come strictly before it.
            for &i in &e {
                let before = (0..n).filter(|&m| scores[m] < scores[i] || (scores[m] == scores[i] && m < i)).count();
                prop_assert!(before < k, "index {} has {} predecessors", i, before);
            }
            for w in e.windows(2) {
                prop_assert!(scores[w[0]] < scores[w[1]] || (scores[w[0]] == scores[w[1]] && w[0] < w[1]));
            }
        }
    }
}
