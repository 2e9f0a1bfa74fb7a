//! A task's prior: the policy file checked against the task's observation and action.

use std::path::Path;

use super::plant::PlantTask;
use crate::policy::gaussian::GaussianPolicy;
use crate::policy::io::{load_policy, PolicyIoError};

/// Loads a prior for task `T`: any file of [`crate::policy::io::save_policy`] whose
/// observation layout, observation length and action length are the task's.
pub fn load_task_prior<T: PlantTask>(path: &Path) -> Result<GaussianPolicy, PolicyIoError> {
    let (policy, meta) = load_policy(path)?;
    let invalid = |reason: String| PolicyIoError::Invalid { path: path.to_path_buf(), reason };
    if meta.observation_layout != T::OBS_LAYOUT {
        return Err(invalid(format!(
            "observation layout '{}' is not the {} task's '{}'",
            meta.observation_layout,
            T::NAME,
            T::OBS_LAYOUT
        )));
    }
    if meta.obs_dim != T::OBS_DIM || meta.act_dim != T::ACTION_DIM {
        return Err(invalid(format!(
            "obs_dim {} and act_dim {}, the {} task's are {} and {}",
            meta.obs_dim,
            meta.act_dim,
            T::NAME,
            T::OBS_DIM,
            T::ACTION_DIM
        )));
    }
    Ok(policy)
}
