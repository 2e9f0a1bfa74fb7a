//! Evaluation suites: which controllers, objects and plant conditions to run,
//! how many episodes, and how to lay out the report.
//!
//! A suite file (`configs/suites/*.toml`):
//!
//! ```toml
//! name = "performance"
//! paper = "Table II, Fig. 2"           # shown in the report headings
//! planner_config = "../default.toml"   # relative to this file
//! policy = "../../assets/policy/x.safetensors"  # optional prior pin, relative to this file
//! seed = 2025
//! episodes = 100                       # default 100, the paper's
//! duration_s = 15.0                    # optional episode length override
//! target_sampling = "default"          # or "near-boundary"
//! # [workspace] x_min = .. x_max = .. y_min = .. y_max = ..   (Eq. (20) box, optional)
//! # [boundary_band] inside_m = 0.05 outside_m = 0.15  (near-boundary targets; default 0.05 / 0.02)
//!
//! [report]
//! group_by = "object"                  # "none" | "object" | "condition": one table per group
//! violation_row = false                # add the "Constr. Viol. (%)" row
//! plots = ["success-bars", "error-traces"]   # and/or "workspace"
//!
//! [[cells]]
//! controller = "pg-cem"                # a list expands: every combination is one cell
//! object = ["prism", "cube"]           # default "prism"
//! condition = "nominal"                # default "nominal"; the plant's perturbation (Table V)
//! domains = 1                          # default 1; planner domains D
//! risk = "nominal"                     # default "nominal"; aggregator for D > 1
//! label = "PG-CEM"                     # optional series label (default from controller, D, risk)
//! variant = "eta0"                     # optional, makes the cell id unique when only overrides differ
//! overrides = { cem = { eta = 0.0 } }  # deep-merged into the planner config
//! ```
//!
//! Episode seeds depend on the suite seed and the episode index only
//! ([`episode_seed`]), so every cell faces the same initial and target poses.

use std::path::{Path, PathBuf};

use pgcem_planner::condition::Condition;
use pgcem_planner::config::{ControllerKind, RiskKind};
use pgcem_worker::assets::ObjectSpec;
use pgcem_worker::task::push::params::Workspace;
use pgcem_worker::task::push::sampling::BoundaryBand;
use serde::{Deserialize, Serialize};

/// Episodes per cell when the suite does not say (the paper's 100).
pub const DEFAULT_EPISODES: u64 = 100;

/// Why a suite could not be loaded.
#[derive(Debug, thiserror::Error)]
pub enum SuiteError {
    #[error("cannot read suite file {path}: {source}")]
    Read { path: PathBuf, source: std::io::Error },
    #[error("suite file {path} is not valid: {source}")]
    Parse { path: PathBuf, source: toml::de::Error },
    #[error("suite {suite}: {reason}")]
    Invalid { suite: String, reason: String },
}

/// How targets are drawn.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum TargetSampling {
    /// The task's usual target distribution (around the initial pose).
    #[default]
    Default,
    /// Targets near or slightly outside the workspace boundary (Table VI, Fig. 7).
    NearBoundary,
}

/// Cell attribute that splits the report into one table per value.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum GroupBy {
    #[default]
    None,
    Object,
    Condition,
}

/// Figures a report draws.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum PlotKind {
    /// Success rate bars with Wilson 95% whiskers (Figs. 4-6).
    SuccessBars,
    /// Mean position / orientation error against time with 1-sigma bands (Fig. 2).
    ErrorTraces,
    /// Top-down workspace boundary, initial and target positions (Fig. 7).
    Workspace,
}

/// Report layout of a suite.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ReportSpec {
    #[serde(default)]
    pub group_by: GroupBy,
    /// Add the "Constr. Viol. (%)" row (Table VI).
    #[serde(default)]
    pub violation_row: bool,
    #[serde(default = "default_plots")]
    pub plots: Vec<PlotKind>,
}

impl Default for ReportSpec {
    fn default() -> Self {
        ReportSpec { group_by: GroupBy::None, violation_row: false, plots: default_plots() }
    }
}

fn default_plots() -> Vec<PlotKind> {
    vec![PlotKind::SuccessBars, PlotKind::ErrorTraces]
}

/// One column of the evaluation: a controller configuration under one plant condition.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Cell {
    /// Unique key (`controller:object:condition:dD:risk[+variant]`), the `cell` of `episodes.jsonl`.
    pub id: String,
    /// Series label in tables and plots.
    pub label: String,
    pub controller: ControllerKind,
    pub object: ObjectSpec,
    /// Plant condition; the planner's model stays nominal unless D > 1.
    pub condition: Condition,
    pub domains: usize,
    pub risk: RiskKind,
    /// Deep-merged into the base planner config ([`apply_overrides`]).
    pub overrides: toml::Table,
}

impl Cell {
    /// Value of the report's grouping attribute.
    pub fn group(&self, by: GroupBy) -> String {
        match by {
            GroupBy::None => "all".into(),
            GroupBy::Object => self.object.label(),
            GroupBy::Condition => self.condition.to_string(),
        }
    }
}

/// A loaded, validated suite with its cells expanded.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Suite {
    pub name: String,
    pub description: String,
    /// Paper reference for headings, e.g. "Table II, Fig. 2".
    pub paper: String,
    /// Base planner config, resolved against the suite file's folder.
    pub planner_config: PathBuf,
    /// The policy prior the suite's cells use, resolved like `planner_config`;
    /// `None`: the shipped default. `pgcem eval --policy` overrides it.
    pub policy: Option<PathBuf>,
    pub seed: u64,
    pub episodes: u64,
    pub duration_s: Option<f64>,
    pub target_sampling: TargetSampling,
    pub workspace: Option<Workspace>,
    /// Near-boundary targets' band; `None`: [`BoundaryBand::NEAR`].
    #[serde(default)]
    pub boundary_band: Option<BoundaryBand>,
    pub report: ReportSpec,
    pub cells: Vec<Cell>,
}

/// What the episode runner needs to run one episode of a suite.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EpisodeSpec {
    pub suite: String,
    /// [`Cell::id`].
    pub cell: String,
    pub controller: ControllerKind,
    pub object: ObjectSpec,
    pub condition: Condition,
    pub domains: usize,
    pub risk: RiskKind,
    pub overrides: toml::Table,
    pub planner_config: PathBuf,
    pub target_sampling: TargetSampling,
    /// Workspace of Eq. (20) for this suite, replacing the planner config's.
    pub workspace: Option<Workspace>,
    /// Near-boundary targets' band; `None`: [`BoundaryBand::NEAR`].
    #[serde(default)]
    pub boundary_band: Option<BoundaryBand>,
    /// [`episode_seed`]`(suite seed, episode_index)`.
    pub seed: u64,
    pub episode_index: u64,
    /// Episode length override (s); `None`: the planner config's.
    pub duration_s: Option<f64>,
}

impl EpisodeSpec {
    /// The planner config of this episode as TOML text, for
    /// `PlannerConfig::from_toml_str`: the base file with the cell's
    /// `overrides` deep-merged, then the spec's own fields set (they win):
    /// `planner.controller`, `randomization.domains`, `randomization.risk`,
    /// `episode.duration_s` (if overridden) and `constraints.{x_min, x_max,
    /// y_min, y_max}` (if the suite has a workspace). The seed is not written:
    /// TOML integers are i64 and half the seeds exceed it; pass
    /// [`EpisodeSpec::seed`] to the episode directly.
    pub fn planner_config_toml(&self) -> Result<String, SuiteError> {
        let path = &self.planner_config;
        let text = std::fs::read_to_string(path)
            .map_err(|source| SuiteError::Read { path: path.clone(), source })?;
        let base: toml::Table =
            toml::from_str(&text).map_err(|source| SuiteError::Parse { path: path.clone(), source })?;
        Ok(self.resolve_planner_config(base).to_string())
    }

    /// [`Self::planner_config_toml`] on an already parsed base config.
    pub fn resolve_planner_config(&self, mut config: toml::Table) -> toml::Table {
        apply_overrides(&mut config, &self.overrides);
        let mut set = |section: &str, key: &str, value: toml::Value| {
            let entry =
                config.entry(section.to_string()).or_insert_with(|| toml::Value::Table(toml::Table::new()));
            if !entry.is_table() {
                *entry = toml::Value::Table(toml::Table::new());
            }
            if let toml::Value::Table(t) = entry {
                t.insert(key.to_string(), value);
            }
        };
        set("planner", "controller", self.controller.as_str().into());
        set("randomization", "domains", toml::Value::Integer(self.domains as i64));
        set("randomization", "risk", self.risk.as_str().into());
        if let Some(d) = self.duration_s {
            set("episode", "duration_s", d.into());
        }
        if let Some(w) = &self.workspace {
            for (key, v) in [("x_min", w.x_min), ("x_max", w.x_max), ("y_min", w.y_min), ("y_max", w.y_max)] {
                set("constraints", key, v.into());
            }
        }
        config
    }
}

#[derive(Deserialize)]
#[serde(untagged)]
enum OneOrMany<T> {
    One(T),
    Many(Vec<T>),
}

impl<T: Clone> OneOrMany<T> {
    fn values(&self) -> Vec<T> {
        match self {
            OneOrMany::One(v) => vec![v.clone()],
            OneOrMany::Many(v) => v.clone(),
        }
    }
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct CellTemplate {
    controller: OneOrMany<String>,
    object: Option<OneOrMany<String>>,
    condition: Option<OneOrMany<String>>,
    domains: Option<OneOrMany<usize>>,
    risk: Option<OneOrMany<String>>,
    label: Option<String>,
    variant: Option<String>,
    #[serde(default)]
    overrides: toml::Table,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct SuiteFile {
    name: String,
    #[serde(default)]
    description: String,
    #[serde(default)]
    paper: String,
    planner_config: PathBuf,
    policy: Option<PathBuf>,
    seed: u64,
    #[serde(default = "default_episodes")]
    episodes: u64,
    duration_s: Option<f64>,
    #[serde(default)]
    target_sampling: TargetSampling,
    workspace: Option<Workspace>,
    boundary_band: Option<BoundaryBand>,
    #[serde(default)]
    report: ReportSpec,
    cells: Vec<CellTemplate>,
}

fn default_episodes() -> u64 {
    DEFAULT_EPISODES
}

impl Suite {
    /// Reads and validates a suite file.
    pub fn load(path: impl AsRef<Path>) -> Result<Suite, SuiteError> {
        let path = path.as_ref();
        let text =
            std::fs::read_to_string(path).map_err(|source| SuiteError::Read { path: path.into(), source })?;
        let base = path.parent().unwrap_or(Path::new("."));
        Suite::from_toml(&text, base).map_err(|e| match e {
            SuiteError::Parse { source, .. } => SuiteError::Parse { path: path.into(), source },
            other => other,
        })
    }

    /// Parses suite text; a relative `planner_config` is taken relative to `base_dir`.
    pub fn from_toml(text: &str, base_dir: &Path) -> Result<Suite, SuiteError> {
        let file: SuiteFile = toml::from_str(text)
            .map_err(|source| SuiteError::Parse { path: PathBuf::from("<text>"), source })?;
        let invalid = |reason: String| SuiteError::Invalid { suite: file.name.clone(), reason };
        if file.name.is_empty()
            || !file.name.chars().all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_')
        {
            return Err(invalid(format!("name {:?} must be non-empty [A-Za-z0-9_-]", file.name)));
        }
        if file.episodes == 0 {
            return Err(invalid("episodes must be at least 1".into()));
        }
        if let Some(d) = file.duration_s {
            check_duration(d).map_err(invalid)?;
        }
        if let Some(w) = &file.workspace {
            if !(w.x_min < w.x_max && w.y_min < w.y_max) {
                return Err(invalid(format!(
                    "workspace {w:?} is empty (needs x_min < x_max, y_min < y_max)"
                )));
            }
        }
        if file.target_sampling == TargetSampling::NearBoundary && file.workspace.is_none() {
            return Err(invalid("target_sampling = \"near-boundary\" needs a [workspace]".into()));
        }
        if let Some(band) = &file.boundary_band {
            if file.target_sampling != TargetSampling::NearBoundary {
                return Err(invalid("[boundary_band] needs target_sampling = \"near-boundary\"".into()));
            }
            band.check().map_err(invalid)?;
        }
        if file.report.plots.contains(&PlotKind::Workspace) && file.workspace.is_none() {
            return Err(invalid("the workspace plot needs a [workspace]".into()));
        }
        if file.cells.is_empty() {
            return Err(invalid("no [[cells]]".into()));
        }
        let mut cells = Vec::new();
        for (i, template) in file.cells.iter().enumerate() {
            expand(template, &mut cells).map_err(|reason| invalid(format!("cells[{i}]: {reason}")))?;
        }
        for (i, a) in cells.iter().enumerate() {
            for b in &cells[..i] {
                if a.id == b.id {
                    return Err(invalid(format!("two cells are both {}; give one a `variant`", a.id)));
                }
                if a.label == b.label && a.group(file.report.group_by) == b.group(file.report.group_by) {
                    return Err(invalid(format!(
                        "cells {} and {} share the label {:?} within one table; give them distinct labels",
                        b.id, a.id, a.label
                    )));
                }
            }
        }
        let resolve = |p: &Path| if p.is_absolute() { p.to_path_buf() } else { base_dir.join(p) };
        Ok(Suite {
            name: file.name,
            description: file.description,
            paper: file.paper,
            planner_config: resolve(&file.planner_config),
            policy: file.policy.as_deref().map(resolve),
            seed: file.seed,
            episodes: file.episodes,
            duration_s: file.duration_s,
            target_sampling: file.target_sampling,
            workspace: file.workspace,
            boundary_band: file.boundary_band,
            report: file.report,
            cells,
        })
    }

    /// The cell with this id.
    pub fn cell(&self, id: &str) -> Option<&Cell> {
        self.cells.iter().find(|c| c.id == id)
    }

    /// Episode `episode_index` of `cell`. `duration_s` overrides the suite's length.
    pub fn episode_spec(&self, cell: &Cell, episode_index: u64, duration_s: Option<f64>) -> EpisodeSpec {
        EpisodeSpec {
            suite: self.name.clone(),
            cell: cell.id.clone(),
            controller: cell.controller,
            object: cell.object.clone(),
            condition: cell.condition,
            domains: cell.domains,
            risk: cell.risk,
            overrides: cell.overrides.clone(),
            planner_config: self.planner_config.clone(),
            target_sampling: self.target_sampling,
            workspace: self.workspace,
            boundary_band: self.boundary_band,
            seed: episode_seed(self.seed, episode_index),
            episode_index,
            duration_s: duration_s.or(self.duration_s),
        }
    }

    /// Group values in order of first appearance.
    pub fn groups(&self) -> Vec<String> {
        let mut groups: Vec<String> = Vec::new();
        for cell in &self.cells {
            let g = cell.group(self.report.group_by);
            if !groups.contains(&g) {
                groups.push(g);
            }
        }
        groups
    }

    /// Series labels in order of first appearance.
    pub fn labels(&self) -> Vec<String> {
        let mut labels: Vec<String> = Vec::new();
        for cell in &self.cells {
            if !labels.contains(&cell.label) {
                labels.push(cell.label.clone());
            }
        }
        labels
    }
}

/// Checks an episode length (also used for the `--duration` override).
pub fn check_duration(duration_s: f64) -> Result<(), String> {
    if duration_s.is_finite() && duration_s > 0.0 {
        Ok(())
    } else {
        Err(format!("duration_s must be a positive number of seconds, got {duration_s}"))
    }
}

fn expand(t: &CellTemplate, out: &mut Vec<Cell>) -> Result<(), String> {
    /// The names in `v` (or `default` without any), each parsed by its type's spelling.
    fn parsed<T: std::str::FromStr>(v: Option<&OneOrMany<String>>, default: T) -> Result<Vec<T>, String>
    where
        T::Err: std::fmt::Display,
    {
        match v {
            None => Ok(vec![default]),
            Some(names) => {
                names.values().iter().map(|n| n.parse().map_err(|e: T::Err| e.to_string())).collect()
            }
        }
    }
    let controllers: Vec<ControllerKind> = parsed(Some(&t.controller), ControllerKind::Policy)?;
    let objects = parsed(t.object.as_ref(), ObjectSpec::Prism)?;
    let conditions = parsed(t.condition.as_ref(), Condition::Nominal)?;
    let domains = t.domains.as_ref().map(OneOrMany::values).unwrap_or_else(|| vec![1]);
    let risks = parsed(t.risk.as_ref(), RiskKind::Nominal)?;
    for (what, empty) in [
        ("controller", controllers.is_empty()),
        ("object", objects.is_empty()),
        ("condition", conditions.is_empty()),
        ("domains", domains.is_empty()),
        ("risk", risks.is_empty()),
    ] {
        if empty {
            return Err(format!("empty {what} list"));
        }
    }
    if let Some(v) = &t.variant {
        if v.is_empty() || v.contains(':') {
            return Err(format!("variant {v:?} must be non-empty and free of ':'"));
        }
    }
    for object in &objects {
        if let ObjectSpec::Path(p) = object {
            if p.extension().is_none_or(|e| e != "xml") {
                let shipped: Vec<String> = ObjectSpec::SHIPPED.iter().map(ObjectSpec::label).collect();
                return Err(format!(
                    "unknown object {:?} (expected one of {} or an MJCF file ending in .xml)",
                    p.display().to_string(),
                    shipped.join(", ")
                ));
            }
        }
    }
    for &controller in &controllers {
        for object in &objects {
            for &condition in &conditions {
                for &d in &domains {
                    if d == 0 || d > pgcem_protocol::MAX_DOMAINS {
                        return Err(format!("domains = {d} is outside 1..={}", pgcem_protocol::MAX_DOMAINS));
                    }
                    for &risk in &risks {
                        if d > 1 && risk == RiskKind::Nominal {
                            return Err(format!("domains = {d} needs a risk aggregator other than nominal"));
                        }
                        if d > 1 && controller == ControllerKind::Policy {
                            return Err("the policy plans nothing: domains must be 1".into());
                        }
                        let mut id = format!("{controller}:{object}:{condition}:d{d}:{risk}");
                        if let Some(v) = &t.variant {
                            id = format!("{id}+{v}");
                        }
                        out.push(Cell {
                            id,
                            label: t.label.clone().unwrap_or_else(|| default_label(controller, d, risk)),
                            controller,
                            object: object.clone(),
                            condition,
                            domains: d,
                            risk,
                            overrides: t.overrides.clone(),
                        });
                    }
                }
            }
        }
    }
    Ok(())
}

/// Paper-style series label: "Policy", "CEM", "PG-CEM", "PG-CCEM", plus " DR + <risk>" for D > 1.
pub fn default_label(controller: ControllerKind, domains: usize, risk: RiskKind) -> String {
    let base = match controller {
        ControllerKind::Policy => "Policy".to_string(),
        other => other.as_str().to_uppercase(),
    };
    if domains > 1 {
        format!("{base} DR + {}", risk.as_str().to_uppercase())
    } else {
        base
    }
}

/// Seed of episode `episode_index`: the (episode_index + 1)-th output of a
/// SplitMix64 generator started at `suite_seed`, i.e.
/// z = suite_seed + (i + 1) * 0x9E3779B97F4A7C15 (wrapping), then
/// z = (z ^ z >> 30) * 0xBF58476D1CE4E5B9, z = (z ^ z >> 27) * 0x94D049BB133111EB,
/// seed = z ^ z >> 31. It does not depend on the cell, so all controllers face
/// the same poses.
pub fn episode_seed(suite_seed: u64, episode_index: u64) -> u64 {
    const GOLDEN_GAMMA: u64 = 0x9E37_79B9_7F4A_7C15;
    let mut z = suite_seed.wrapping_add(GOLDEN_GAMMA.wrapping_mul(episode_index.wrapping_add(1)));
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Deep-merges `overrides` into `base`: tables merge key by key, any other
/// value (arrays included) replaces the base value.
pub fn apply_overrides(base: &mut toml::Table, overrides: &toml::Table) {
    for (key, value) in overrides {
        match (base.get_mut(key), value) {
            (Some(toml::Value::Table(b)), toml::Value::Table(o)) => apply_overrides(b, o),
            _ => {
                base.insert(key.clone(), value.clone());
            }
        }
    }
}
