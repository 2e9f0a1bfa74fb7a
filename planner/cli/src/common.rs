//! What several commands share: loading the config, the prior and a scene, TOML
//! settings files, the Ctrl-C/SIGTERM flag and the one-line error.

use std::path::Path;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;

use anyhow::{Context, Result};

use pgcem_planner::config::PlannerConfig;
use pgcem_worker::assets::ObjectSpec;
use pgcem_worker::policy::Prior;
use pgcem_worker::task::plant::PlantTask;
use pgcem_worker::task::prior::load_task_prior;
use pgcem_worker::task::push::PushModel;

/// Loads the planner config (file or the built-in default).
pub fn load_config(path: Option<&Path>) -> Result<PlannerConfig> {
    let cfg = match path {
        Some(p) => PlannerConfig::load(p).with_context(|| format!("loading config {}", p.display()))?,
        None => PlannerConfig::default(),
    };
    Ok(cfg)
}

/// Loads the push task's prior from `path`, or from the shipped default if it exists.
pub fn load_policy_opt(path: Option<&Path>, required: bool) -> Result<Option<Arc<dyn Prior>>> {
    load_task_policy_opt::<PushModel>(path, required)
}

/// Loads task `T`'s prior from `path`, or from the task's shipped default if it exists;
/// the file must be of the task's observation and action.
pub fn load_task_policy_opt<T: PlantTask>(
    path: Option<&Path>,
    required: bool,
) -> Result<Option<Arc<dyn Prior>>> {
    let Some(p) = path.map(Path::to_path_buf).or_else(T::default_prior) else {
        if required {
            anyhow::bail!(
                "the {} task has no shipped prior: pass --policy FILE (e.g. one `pgcem bc` trained)",
                T::NAME
            );
        }
        return Ok(None);
    };
    if !p.exists() {
        if required || path.is_some() {
            anyhow::bail!(
                "policy file {} does not exist (train one with `pgcem train` or pass --policy)",
                p.display()
            );
        }
        return Ok(None);
    }
    let prior = load_task_prior::<T>(&p).with_context(|| format!("loading policy {}", p.display()))?;
    Ok(Some(Arc::new(prior)))
}

pub fn scene(object: &str) -> Result<Arc<PushModel>> {
    let object: ObjectSpec = object.parse().expect("infallible");
    Ok(Arc::new(PushModel::load(&object).with_context(|| format!("loading the {object} scene"))?))
}

/// The settings in the TOML file `path`, or the defaults without one.
pub fn toml_or_default<T: serde::de::DeserializeOwned + Default>(path: Option<&Path>) -> Result<T> {
    let Some(p) = path else { return Ok(T::default()) };
    let text = std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?;
    toml::from_str(&text).with_context(|| format!("parsing {}", p.display()))
}

/// A flag raised by the first Ctrl-C or SIGTERM (printing `first`); a second
/// signal prints `second` and exits at once with status 130.
pub fn stop_on_signal(first: &'static str, second: &'static str) -> Result<Arc<AtomicBool>> {
    use std::sync::atomic::Ordering;
    let stop = Arc::new(AtomicBool::new(false));
    let flag = stop.clone();
    ctrlc::set_handler(move || {
        if flag.swap(true, Ordering::SeqCst) {
            eprintln!("{second}");
            std::process::exit(130);
        }
        eprintln!("{first}");
    })
    .context("installing the Ctrl-C/SIGTERM handler")?;
    Ok(stop)
}

/// The one line `pgcem` prints for a failed command: the error and each of its causes,
/// joined by ": ", leaving out a cause whose text the message before it already ends with
/// (this crate's thiserror messages spell out their source, anyhow's `{:#}` would repeat it).
pub fn error_line(e: &anyhow::Error) -> String {
    let mut line = String::new();
    let mut previous = String::new();
    for cause in e.chain() {
        let text = cause.to_string();
        if !previous.ends_with(&text) {
            if !line.is_empty() {
                line.push_str(": ");
            }
            line.push_str(&text);
        }
        previous = text;
    }
    line
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn error_line_names_each_cause_once() {
        let io = std::io::Error::new(std::io::ErrorKind::NotFound, "no such file");
        let suite = pgcem_eval::suite::SuiteError::Read { path: "s.toml".into(), source: io };
        let e = anyhow::Error::new(suite).context("loading suite s.toml");
        assert_eq!(error_line(&e), "loading suite s.toml: cannot read suite file s.toml: no such file");
        // A cause the message does not spell out is kept.
        let e = anyhow::Error::new(std::io::Error::other("disk full")).context("cannot write a.json");
        assert_eq!(error_line(&e), "cannot write a.json: disk full");
    }
}
