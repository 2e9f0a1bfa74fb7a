//! Domain models of one scene (Section III-D), built on demand and kept while
//! theta_d repeats.

use std::sync::Arc;

use pgcem_protocol::DomainParams;

use super::PushModel;
use crate::mujoco::MjError;

/// Domain models built from one nominal scene, reused while theta_d stays the same.
///
/// Online randomization draws new theta_d every iteration; a rebuild costs one
/// `mj_copyModel` + `mj_setConst`, far below one batch of rollouts.
pub struct DomainCache {
    nominal: Arc<PushModel>,
    built: Vec<(DomainParams, Arc<PushModel>)>,
    capacity: usize,
}

impl DomainCache {
    /// A cache holding at most `capacity` domain models besides the nominal one.
    pub fn new(nominal: Arc<PushModel>, capacity: usize) -> DomainCache {
        DomainCache { nominal, built: Vec::new(), capacity: capacity.max(1) }
    }

    /// The nominal scene.
    pub fn nominal(&self) -> &Arc<PushModel> {
        &self.nominal
    }

    /// The model of domain `params` (the nominal model itself for nominal params).
    pub fn get(&mut self, params: &DomainParams) -> Result<Arc<PushModel>, MjError> {
        if *params == DomainParams::NOMINAL {
            return Ok(self.nominal.clone());
        }
        if let Some((_, m)) = self.built.iter().find(|(p, _)| p == params) {
            return Ok(m.clone());
        }
        let m = Arc::new(self.nominal.with_domain(params)?);
        if self.built.len() >= self.capacity {
            self.built.remove(0);
        }
        self.built.push((*params, m.clone()));
        Ok(m)
    }
}
