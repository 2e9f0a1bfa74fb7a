//! Online domain randomization (Section III-D) and the planner's seeded RNG streams.
//!
//! Every iteration of every control step draws D fresh domains theta_d ~ p(theta):
//! object mass x U(mass_range), sliding friction x U(friction_range). The draw
//! comes from an RNG keyed by (seed, step, iteration), so a run replays exactly
//! and one step's domains do not depend on how many draws earlier steps made.
//! Risk `nominal` plans in the single nominal domain [`DomainParams::NOMINAL`].

use pgcem_protocol::DomainParams;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::config::{RandomizationSection, RiskKind};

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
    Nominal,
    /// `count` domains with scales drawn uniformly from the ranges.
    Uniform { count: usize, mass_range: [f64; 2], friction_range: [f64; 2], seed: u64 },
}

impl DomainSampler {
    /// From `[randomization]`; `run_seed` seeds the draws unless the section sets its own seed.
    pub fn new(cfg: &RandomizationSection, run_seed: u64) -> Self {
        match cfg.risk {
            RiskKind::Nominal => DomainSampler::Nominal,
            _ => DomainSampler::Uniform {
                count: cfg.domains.max(1),
                mass_range: cfg.mass_range,
                friction_range: cfg.friction_range,
                seed: cfg.seed.unwrap_or(run_seed),
            },
        }
    }

    /// D.
    pub fn count(&self) -> usize {
        match self {
            DomainSampler::Nominal => 1,
            DomainSampler::Uniform { count, .. } => *count,
        }
    }

    /// Writes the D domains of (step, iteration) into `out` (reused, cleared first).
    pub fn sample_into(&self, step: u64, iteration: u32, out: &mut Vec<DomainParams>) {
        out.clear();
        match self {
            DomainSampler::Nominal => out.push(DomainParams::NOMINAL),
            DomainSampler::Uniform { count, mass_range, friction_range, seed } => {
                let mut rng = stream_rng(*seed, step, iteration, RngStream::Domains);
                for _ in 0..*count {
                    let mass_scale = uniform(&mut rng, *mass_range);
                    let friction_scale = uniform(&mut rng, *friction_range);
                    out.push(DomainParams { mass_scale, friction_scale });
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

    #[test]
    fn nominal_is_one_nominal_domain() {
        let s = DomainSampler::new(&section(RiskKind::Nominal, 1), 3);
        let mut out = Vec::new();
        s.sample_into(5, 0, &mut out);
        assert_eq!(out, [DomainParams::NOMINAL]);
        assert_eq!(s.count(), 1);
    }

    #[test]
    fn uniform_domains_lie_in_ranges_and_vary() {
        let s = DomainSampler::new(&section(RiskKind::Average, 4), 11);
        let mut out = Vec::new();
        let mut seen = Vec::new();
        for step in 0..50 {
            for it in 0..2 {
                s.sample_into(step, it, &mut out);
                assert_eq!(out.len(), 4);
                for d in &out {
                    assert!((0.5..=2.0).contains(&d.mass_scale), "{d:?}");
                    assert!((0.3..=2.0).contains(&d.friction_scale), "{d:?}");
                }
                seen.extend(out.iter().map(|d| d.mass_scale));
            }
        }
        // 400 draws of U(0.5, 2): mean near 1.25, both ends reached.
        let mean = seen.iter().sum::<f64>() / seen.len() as f64;
        assert!((mean - 1.25).abs() < 0.1, "mean {mean}");
        assert!(seen.iter().any(|m| *m < 0.6) && seen.iter().any(|m| *m > 1.9));
    }

    #[test]
    fn draws_replay_by_seed_step_and_iteration() {
        let s = DomainSampler::new(&section(RiskKind::Cvar, 3), 42);
        let (mut a, mut b) = (Vec::new(), Vec::new());
        s.sample_into(7, 1, &mut a);
        s.sample_into(7, 0, &mut b);
        assert_ne!(a, b, "iterations differ");
        s.sample_into(8, 1, &mut b);
        assert_ne!(a, b, "steps differ");
        s.sample_into(7, 1, &mut b);
        assert_eq!(a, b, "same key, same draw");
        DomainSampler::new(&section(RiskKind::Cvar, 3), 43).sample_into(7, 1, &mut b);
        assert_ne!(a, b, "seeds differ");
        let own = RandomizationSection { seed: Some(42), ..section(RiskKind::Cvar, 3) };
        DomainSampler::new(&own, 999).sample_into(7, 1, &mut b);
        assert_eq!(a, b, "the section's seed overrides the run seed");
    }

    #[test]
    fn streams_are_distinct() {
        let mut a = stream_rng(1, 2, 3, RngStream::Domains);
        let mut b = stream_rng(1, 2, 3, RngStream::Samples);
        assert_ne!(a.random::<u64>(), b.random::<u64>());
    }
}
