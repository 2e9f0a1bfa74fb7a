//! The learned terminal value of `[cost] terminal = "value"`: loads `cost.value_file`
//! for a task, checked against the task's observation.

use std::sync::Arc;

use pgcem_worker::task::plant::PlantTask;
use pgcem_worker::value::{load_value, TerminalValue};

use crate::config::{PlannerConfig, TerminalCost};

/// The value the config asks for (`None` with `terminal = "task"`), read for task `T`.
pub fn load_terminal_value<T: PlantTask>(
    cfg: &PlannerConfig,
) -> Result<Option<Arc<dyn TerminalValue>>, String> {
    if cfg.cost.terminal == TerminalCost::Task {
        return Ok(None);
    }
    let path = cfg.cost.value_file.as_ref().ok_or("cost.terminal = \"value\" needs cost.value_file")?;
    let (value, meta) = load_value(path).map_err(|e| format!("cannot load the terminal value: {e}"))?;
    if meta.observation_layout != T::OBS_LAYOUT || meta.obs_dim != T::OBS_DIM {
        return Err(format!(
            "the terminal value {} reads {} observations of layout {:?}, the {} task gives {} of {:?}",
            path.display(),
            meta.obs_dim,
            meta.observation_layout,
            T::NAME,
            T::OBS_DIM,
            T::OBS_LAYOUT
        ));
    }
    Ok(Some(Arc::new(value)))
}
