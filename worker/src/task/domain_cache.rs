//! A task's models of several physics domains (Section III-D), built on demand and
//! kept while theta_d repeats.

use std::sync::Arc;

use pgcem_protocol::DomainParams;

use super::Task;
use crate::mujoco::MjError;

/// Domain models built from one nominal scene, reused while theta_d stays the same.
///
/// Online randomization draws new theta_d every iteration; a rebuild costs one
/// `mj_copyModel` + `mj_setConst`, far below one batch of rollouts.
pub struct DomainCache<T: Task> {
    nominal: Arc<T>,
    built: Vec<(DomainParams, Arc<T>)>,
    capacity: usize,
}

impl<T: Task> DomainCache<T> {
    /// A cache holding at most `capacity` domain models besides the nominal one.
    pub fn new(nominal: Arc<T>, capacity: usize) -> DomainCache<T> {
        DomainCache { nominal, built: Vec::new(), capacity: capacity.max(1) }
    }

    /// The nominal scene.
    pub fn nominal(&self) -> &Arc<T> {
        &self.nominal
    }

    /// The model of domain `params` (the nominal model itself for the nominal domain).
    pub fn get(&mut self, params: &DomainParams) -> Result<Arc<T>, MjError> {
        if *params == self.nominal.domain() {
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
