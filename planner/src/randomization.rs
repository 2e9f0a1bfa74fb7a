//! Online domain randomization (Section III-D) and the planner's seeded RNG streams.
//!
//! Every iteration of every control step draws D fresh domains theta_d ~ p(theta):
//! each of the task's declared domain parameters from U(its range), in the order the
//! task declares them (the push task: object mass, then sliding friction). The draw
//! comes from an RNG keyed by (seed, step, iteration), so a run replays exactly
//! and one step's domains do not depend on how many draws earlier steps made.
//! Risk `nominal` plans in the single nominal domain of the task.

use pgcem_protocol::DomainParams;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::config::{RandomizationSection, RiskKind};
use crate::task_spec::DomainSpec;

/// Independent random streams of the planner; one RNG per (seed, step, iteration, stream).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u64)]
pub enum RngStream {
    /// Physics parameters theta_d.
    Domains = 1,
    /// Candidate control sequences of the sampling controllers.
    Samples = 2,
}

/// The ChaCha8 RNG of one (seed, step, iteration, stream): the four words are
/// the 256-bit key, so distinct tuples give unrelated streams.
pub fn stream_rng(seed: u64, step: u64, iteration: u32, stream: RngStream) -> ChaCha8Rng {
    let mut key = [0u8; 32];
    key[0..8].copy_from_slice(&seed.to_le_bytes());
    key[8..16].copy_from_slice(&step.to_le_bytes());
    key[16..24].copy_from_slice(&u64::from(iteration).to_le_bytes());
    key[24..32].copy_from_slice(&(stream as u64).to_le_bytes());
    ChaCha8Rng::from_seed(key)
}

/// How the D domains of a batch are chosen.
#[derive(Clone, Debug, PartialEq)]
pub enum DomainSampler {
    /// One domain, the nominal model.
    Nominal(DomainParams),
    /// `count` domains with each parameter drawn uniformly from its range.
    Uniform { count: usize, ranges: Vec<[f64; 2]>, seed: u64 },
}

impl DomainSampler {
    /// From `[randomization]` for the task's domain parameters `spec`; `run_seed` seeds
    /// the draws unless the section sets its own seed.
    pub fn new(cfg: &RandomizationSection, spec: &DomainSpec, run_seed: u64) -> Self {
        match cfg.risk {
            RiskKind::Nominal => DomainSampler::Nominal(spec.nominal()),
            _ => DomainSampler::Uniform {
                count: cfg.domains.max(1),
                ranges: spec.ranges.clone(),
                seed: cfg.seed.unwrap_or(run_seed),
            },
        }
    }

    /// The same sampler drawing from the seed `run_seed` (unless the section sets its own).
    pub fn reseeded(&self, cfg: &RandomizationSection, run_seed: u64) -> Self {
        match self {
            DomainSampler::Nominal(d) => DomainSampler::Nominal(*d),
            DomainSampler::Uniform { count, ranges, .. } => DomainSampler::Uniform {
                count: *count,
                ranges: ranges.clone(),
                seed: cfg.seed.unwrap_or(run_seed),
            },
        }
    }

    /// D.
    pub fn count(&self) -> usize {
        match self {
            DomainSampler::Nominal(_) => 1,
            DomainSampler::Uniform { count, .. } => *count,
        }
    }

    /// Writes the D domains of (step, iteration) into `out` (reused, cleared first).
    pub fn sample_into(&self, step: u64, iteration: u32, out: &mut Vec<DomainParams>) {
        out.clear();
        match self {
            DomainSampler::Nominal(d) => out.push(*d),
            DomainSampler::Uniform { count, ranges, seed } => {
                let mut rng = stream_rng(*seed, step, iteration, RngStream::Domains);
                let mut values = [0.0; pgcem_protocol::MAX_DOMAIN_PARAMS];
                let values = &mut values[..ranges.len()];
                for _ in 0..*count {
                    for (v, range) in values.iter_mut().zip(ranges) {
                        *v = uniform(&mut rng, *range);
                    }
                    out.push(DomainParams::new(values).expect("ranges fit the protocol"));
                }
            }
        }
    }
}

/// U(lo, hi); a degenerate or reversed range gives `lo`.
fn uniform(rng: &mut ChaCha8Rng, [lo, hi]: [f64; 2]) -> f64 {
    if hi > lo {
        lo + (hi - lo) * rng.random::<f64>()
    } else {
        lo
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn section(risk: RiskKind, domains: usize) -> RandomizationSection {
        RandomizationSection { risk, domains, ..RandomizationSection::default() }
    }

    /// The push task's domain parameters: mass in [0.5, 2], friction in [0.3, 2].
    fn push() -> DomainSpec {
        DomainSpec {
            names: vec!["mass_scale", "friction_scale"],
            nominal: vec![1.0, 1.0],
            ranges: vec![[0.5, 2.0], [0.3, 2.0]],
        }
    }

    fn nominal() -> DomainParams {
        DomainParams::new(&[1.0, 1.0]).unwrap()
    }

    #[test]
    fn nominal_is_one_nominal_domain() {
        let s = DomainSampler::new(&section(RiskKind::Nominal, 1), &push(), 3);
        let mut out = Vec::new();
        s.sample_into(5, 0, &mut out);
        assert_eq!(out, [nominal()]);
        assert_eq!(s.count(), 1);
    }

    #[test]
    fn uniform_domains_lie_in_ranges_and_vary() {
        let s = DomainSampler::new(&section(RiskKind::Average, 4), &push(), 11);
        let mut out = Vec::new();
        let mut seen = Vec::new();
        for step in 0..50 {
            for it in 0..2 {
                s.sample_into(step, it, &mut out);
                assert_eq!(out.len(), 4);
                for d in &out {
                    assert!((0.5..=2.0).contains(&d.values()[0]), "{d:?}");
                    assert!((0.3..=2.0).contains(&d.values()[1]), "{d:?}");
                }
                seen.extend(out.iter().map(|d| d.values()[0]));
            }
        }
        // 400 draws of U(0.5, 2): mean near 1.25, both ends reached.
        let mean = seen.iter().sum::<f64>() / seen.len() as f64;
        assert!((mean - 1.25).abs() < 0.1, "mean {mean}");
        assert!(seen.iter().any(|m| *m < 0.6) && seen.iter().any(|m| *m > 1.9));
    }

    #[test]
    fn draws_replay_by_seed_step_and_iteration() {
        let s = DomainSampler::new(&section(RiskKind::Cvar, 3), &push(), 42);
        let (mut a, mut b) = (Vec::new(), Vec::new());
        s.sample_into(7, 1, &mut a);
        s.sample_into(7, 0, &mut b);
        assert_ne!(a, b, "iterations differ");
        s.sample_into(8, 1, &mut b);
        assert_ne!(a, b, "steps differ");
        s.sample_into(7, 1, &mut b);
        assert_eq!(a, b, "same key, same draw");
        DomainSampler::new(&section(RiskKind::Cvar, 3), &push(), 43).sample_into(7, 1, &mut b);
        assert_ne!(a, b, "seeds differ");
        let own = RandomizationSection { seed: Some(42), ..section(RiskKind::Cvar, 3) };
        DomainSampler::new(&own, &push(), 999).sample_into(7, 1, &mut b);
        assert_eq!(a, b, "the section's seed overrides the run seed");
    }

    #[test]
    fn streams_are_distinct() {
        let mut a = stream_rng(1, 2, 3, RngStream::Domains);
        let mut b = stream_rng(1, 2, 3, RngStream::Samples);
        assert_ne!(a.random::<u64>(), b.random::<u64>());
    }
}
