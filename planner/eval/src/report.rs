//! Merges run folders (shards, resumed runs) and writes the paper-style report.
//!
//! Per suite, into `<out_dir>/<suite>/`:
//! - `report.md`: one table per group (the suite's `report.group_by`) in the
//!   layout of Tables II-IV / VI: rows Final Pos. Err (m), Final Ori. Err
//!   (deg), Total Cost, Time, all (s), Time, reached (s), [Constr. Viol. (%)], Success Rate (with the
//!   Wilson 95% interval), Episodes; one column per series; entries
//!   "median (Q1-Q3)";
//! - `episodes.csv`, `episodes.json`: the raw per-episode numbers;
//! - `metrics.json`: the aggregated numbers of every cell;
//! - PNG figures: `success_rate.png`, `error_traces_<group>.png`, `workspace.png`.
//!
//! Records are deduplicated by `(cell, episode_index)`; the first folder given wins.
//! Groups none of whose cells has an episode yet (a suite run with `--cells`)
//! are left out of the tables and figures and named in one line of `report.md`.

use std::collections::{BTreeMap, HashSet};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context};
use serde::Serialize;

use pgcem_planner::condition::Condition;
use pgcem_planner::config::{ControllerKind, RiskKind};

use super::metrics::{mean_std_band, CellMetrics, CensoredQuartiles, MedianIqr};
use super::plots::{self, BarSeries, TraceSeries};
use super::runner::{read_records, write_json_file, EpisodeRecord, EPISODES_FILE, SUITE_FILE};
use super::suite::{Cell, GroupBy, PlotKind, Suite};

/// What [`report`] wrote.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ReportOutcome {
    pub suites: Vec<SuiteReport>,
}

/// The report of one suite.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SuiteReport {
    pub suite: String,
    pub dir: PathBuf,
    /// Distinct episodes after deduplication.
    pub episodes: usize,
    /// Records dropped as duplicates of `(cell, episode_index)`.
    pub duplicates: usize,
    pub files: Vec<PathBuf>,
}

#[derive(Serialize)]
struct CellEntry<'a> {
    id: &'a str,
    label: &'a str,
    group: String,
    metrics: CellMetrics,
}

/// Merges the run folders `dirs` and writes one report per suite found into `out_dir`.
pub fn report(dirs: &[PathBuf], out_dir: &Path) -> anyhow::Result<ReportOutcome> {
    if dirs.is_empty() {
        bail!("no run folders given");
    }
    // Suite name -> (definition, records in folder order).
    let mut suites: BTreeMap<String, (Suite, Vec<EpisodeRecord>)> = BTreeMap::new();
    for dir in dirs {
        let suite_path = dir.join(SUITE_FILE);
        let text = std::fs::read_to_string(&suite_path)
            .with_context(|| format!("{} is not a suite run folder (no {SUITE_FILE})", dir.display()))?;
        let suite: Suite = serde_json::from_str(&text)
            .with_context(|| format!("{} is not a suite", suite_path.display()))?;
        let (records, _) = read_records(&dir.join(EPISODES_FILE))?;
        match suites.get_mut(&suite.name) {
            Some((known, all)) => {
                let ids = |s: &Suite| s.cells.iter().map(|c| c.id.clone()).collect::<Vec<_>>();
                if known.seed != suite.seed || ids(known) != ids(&suite) {
                    bail!(
                        "{} holds a different definition of suite {:?} (seed or cells differ) than an earlier folder",
                        dir.display(),
                        suite.name
                    );
                }
                all.extend(records);
            }
            None => {
                suites.insert(suite.name.clone(), (suite, records));
            }
        }
    }
    std::fs::create_dir_all(out_dir).with_context(|| format!("cannot create {}", out_dir.display()))?;
    let mut outcome = ReportOutcome { suites: Vec::new() };
    for (name, (suite, records)) in suites {
        let dir = out_dir.join(&name);
        std::fs::create_dir_all(&dir).with_context(|| format!("cannot create {}", dir.display()))?;
        outcome.suites.push(suite_report(&suite, records, &dir)?);
    }
    Ok(outcome)
}

fn suite_report(suite: &Suite, records: Vec<EpisodeRecord>, dir: &Path) -> anyhow::Result<SuiteReport> {
    let total = records.len();
    let mut seen = HashSet::new();
    let mut unknown = 0;
    let mut kept: Vec<EpisodeRecord> = Vec::with_capacity(records.len());
    for r in records {
        if suite.cell(&r.cell).is_none() {
            unknown += 1;
        } else if seen.insert((r.cell.clone(), r.episode_index)) {
            kept.push(r);
        }
    }
    if unknown > 0 {
        tracing::warn!("suite {}: {unknown} record(s) of cells not in the suite left out", suite.name);
    }
    let duplicates = total - unknown - kept.len();
    let cell_pos = |id: &str| suite.cells.iter().position(|c| c.id == id).unwrap_or(usize::MAX);
    kept.sort_by_key(|r| (cell_pos(&r.cell), r.episode_index));
    let by_cell = |cell: &Cell| kept.iter().filter(|r| r.cell == cell.id).collect::<Vec<_>>();

    let metrics: Vec<CellMetrics> = suite
        .cells
        .iter()
        .map(|c| CellMetrics::from_episodes(&by_cell(c).iter().map(|r| &r.summary).collect::<Vec<_>>()))
        .collect();

    let groups = groups_with_episodes(suite, &metrics);
    let mut files = Vec::new();
    let md = dir.join("report.md");
    std::fs::write(&md, markdown(suite, &groups, &metrics))
        .with_context(|| format!("cannot write {}", md.display()))?;
    files.push(md);

    let csv = dir.join("episodes.csv");
    std::fs::write(&csv, episodes_csv(suite, &kept)?)
        .with_context(|| format!("cannot write {}", csv.display()))?;
    files.push(csv);

    let json = dir.join("episodes.json");
    write_json_file(&json, &kept)?;
    files.push(json);

    let entries: Vec<CellEntry<'_>> = suite
        .cells
        .iter()
        .zip(&metrics)
        .map(|(c, m)| CellEntry {
            id: &c.id,
            label: &c.label,
            group: c.group(suite.report.group_by),
            metrics: m.clone(),
        })
        .collect();
    let metrics_path = dir.join("metrics.json");
    write_json_file(&metrics_path, &entries)?;
    files.push(metrics_path);

    let labels = suite.labels();
    let cell_at = |group: &str, label: &str| {
        suite.cells.iter().position(|c| c.group(suite.report.group_by) == group && c.label == label)
    };
    for plot in &suite.report.plots {
        match plot {
            PlotKind::SuccessBars => {
                let series: Vec<BarSeries> = labels
                    .iter()
                    .map(|label| BarSeries {
                        label: label.clone(),
                        values: groups
                            .iter()
                            .map(|g| cell_at(g, label).and_then(|i| metrics[i].success))
                            .collect(),
                    })
                    .collect();
                let names: Vec<String> = groups.iter().map(|g| group_title(suite, g)).collect();
                let path = dir.join("success_rate.png");
                plots::success_bars(
                    &path,
                    &format!("{}: success rate, Wilson 95% CI", suite.name),
                    &names,
                    &series,
                )?;
                files.push(path);
            }
            PlotKind::ErrorTraces => {
                for group in &groups {
                    let series: Vec<TraceSeries> = labels
                        .iter()
                        .filter_map(|label| cell_at(group, label))
                        .filter_map(|i| trace_series(&suite.cells[i], &by_cell(&suite.cells[i])))
                        .collect();
                    if series.is_empty() {
                        continue;
                    }
                    let path =
                        dir.join(format!("error_traces_{}.png", file_stem(&group_title(suite, group))));
                    let title =
                        format!("{} / {}: mean error, 1-sigma band", suite.name, group_title(suite, group));
                    plots::error_traces(&path, &title, &series, &pgcem_worker::task::push::cost::TOLERANCE)?;
                    files.push(path);
                }
            }
            PlotKind::Workspace => {
                let Some(workspace) = &suite.workspace else {
                    bail!("suite {} has no workspace to plot", suite.name)
                };
                // Poses depend on the episode only, so take each episode once.
                let mut episodes = HashSet::new();
                let (mut initial, mut targets) = (Vec::new(), Vec::new());
                for r in &kept {
                    if episodes.insert(r.episode_index) {
                        initial.push([r.summary.initial_pose[0], r.summary.initial_pose[1]]);
                        targets.push([r.summary.target_pose[0], r.summary.target_pose[1]]);
                    }
                }
                let path = dir.join("workspace.png");
                plots::workspace_plot(
                    &path,
                    &format!("{}: workspace and targets", suite.name),
                    workspace,
                    &initial,
                    &targets,
                )?;
                files.push(path);
            }
        }
    }
    Ok(SuiteReport {
        suite: suite.name.clone(),
        dir: dir.to_path_buf(),
        episodes: kept.len(),
        duplicates,
        files,
    })
}

fn trace_series(cell: &Cell, records: &[&EpisodeRecord]) -> Option<TraceSeries> {
    let dt_s = records.iter().map(|r| r.summary.trace_dt_s).find(|dt| *dt > 0.0)?;
    if records.iter().any(|r| r.summary.trace_dt_s > 0.0 && (r.summary.trace_dt_s - dt_s).abs() > 1e-9) {
        tracing::warn!("cell {}: episodes use different trace intervals; plotting at {dt_s} s", cell.id);
    }
    let pos: Vec<&[f64]> = records.iter().map(|r| r.summary.pos_err_trace.as_slice()).collect();
    let ori: Vec<&[f64]> = records.iter().map(|r| r.summary.ori_err_trace.as_slice()).collect();
    let pos = mean_std_band(&pos);
    if pos.mean.is_empty() {
        return None;
    }
    Some(TraceSeries {
        label: cell.label.clone(),
        dt_s,
        pos,
        ori: mean_std_band(&ori),
        first_success_s: None,
    })
}

/// The suite's groups that hold at least one episode (all of them when none
/// does), so that a partly run suite reports and plots only what was run.
fn groups_with_episodes(suite: &Suite, metrics: &[CellMetrics]) -> Vec<String> {
    let all = suite.groups();
    let run: Vec<String> = all
        .iter()
        .filter(|g| {
            suite
                .cells
                .iter()
                .zip(metrics)
                .any(|(c, m)| c.group(suite.report.group_by) == g.as_str() && m.n > 0)
        })
        .cloned()
        .collect();
    if run.is_empty() {
        all
    } else {
        run
    }
}

/// Heading of a group: the group value, or for ungrouped suites the common object.
fn group_title(suite: &Suite, group: &str) -> String {
    if suite.report.group_by != GroupBy::None {
        return group.to_string();
    }
    let first = &suite.cells[0].object;
    if suite.cells.iter().all(|c| &c.object == first) {
        first.label()
    } else {
        group.to_string()
    }
}

fn file_stem(s: &str) -> String {
    s.chars().map(|c| if c.is_ascii_alphanumeric() || c == '-' || c == '_' { c } else { '_' }).collect()
}

/// "median (Q1-Q3)" of a censored time, "end+" for a quantile beyond the episode end.
fn fmt_censored(c: Option<CensoredQuartiles>, decimals: usize) -> String {
    let Some(c) = c else { return "–".into() };
    let q = |v: Option<f64>| v.map_or("end+".to_string(), |v| format!("{v:.decimals$}"));
    format!("{} ({}-{})", q(c.median), q(c.q1), q(c.q3))
}

fn fmt_median_iqr(m: Option<MedianIqr>, decimals: usize) -> String {
    match m {
        Some(m) => format!("{:.d$} ({:.d$}-{:.d$})", m.median, m.q1, m.q3, d = decimals),
        None => "–".into(),
    }
}

/// The Markdown report: a heading, one table per group in `groups`, and a line
/// naming the suite's groups left out for want of episodes.
fn markdown(suite: &Suite, groups: &[String], metrics: &[CellMetrics]) -> String {
    let mut out = String::new();
    let _ = writeln!(out, "# {}", suite.name);
    if !suite.paper.is_empty() {
        let _ = writeln!(out, "\nPaper: {}.", suite.paper);
    }
    if !suite.description.is_empty() {
        let _ = writeln!(out, "\n{}", suite.description.trim());
    }
    let _ = writeln!(
        out,
        "\nEntries are median (Q1-Q3), quartiles by linear interpolation (type 7). Success: final position error \
         < 0.05 m and orientation error < 15 deg; the interval is the Wilson 95% interval. Time (s): first time \
         the success test held: over all episodes with the never-reached ones censored at the episode end \
         (as the paper's Table II; end+: beyond it), and over the episodes that reached it (their number r \
         beside it). Seed {}.",
        suite.seed
    );
    let missing: Vec<String> = suite.groups().into_iter().filter(|g| !groups.contains(g)).collect();
    if !missing.is_empty() {
        let _ = writeln!(out, "\nNo episodes yet (not reported): {}.", missing.join(", "));
    }
    for group in groups {
        let cells: Vec<usize> = (0..suite.cells.len())
            .filter(|&i| suite.cells[i].group(suite.report.group_by) == *group)
            .collect();
        let _ = writeln!(out, "\n## {}\n", group_title(suite, group));
        let mut row = |name: &str, cell: &dyn Fn(usize) -> String| {
            let _ = write!(out, "| {name} |");
            for &i in &cells {
                let _ = write!(out, " {} |", cell(i));
            }
            let _ = writeln!(out);
        };
        row("Metric", &|i| suite.cells[i].label.clone());
        row("---", &|_| "---".into());
        row("", &|_| "Med. (IQR)".into());
        row("Final Pos. Err (m)", &|i| fmt_median_iqr(metrics[i].final_pos_err_m, 3));
        row("Final Ori. Err (deg)", &|i| fmt_median_iqr(metrics[i].final_ori_err_deg, 1));
        row("Total Cost", &|i| fmt_median_iqr(metrics[i].total_cost, 0));
        row("Time, all (s)", &|i| fmt_censored(metrics[i].time_to_success_s.censored, 2));
        row("Time, reached (s)", &|i| {
            let t = &metrics[i].time_to_success_s;
            format!("{}, r={}", fmt_median_iqr(t.reached_stats, 2), t.reached)
        });
        if suite.report.violation_row {
            row("Constr. Viol. (%)", &|i| fmt_median_iqr(metrics[i].violation_pct, 2));
        }
        row("Success Rate", &|i| match metrics[i].success {
            Some(s) => format!("{:.1}% ({:.1}-{:.1})", 100.0 * s.rate, 100.0 * s.ci_low, 100.0 * s.ci_high),
            None => "–".into(),
        });
        row("Episodes (n)", &|i| metrics[i].n.to_string());
    }
    out
}

/// One row of `episodes.csv`; the column names are the field names.
#[derive(Serialize)]
struct EpisodeRow<'a> {
    suite: &'a str,
    cell: &'a str,
    label: &'a str,
    group: String,
    controller: ControllerKind,
    object: String,
    condition: Condition,
    domains: usize,
    risk: RiskKind,
    backend: &'a str,
    episode_index: u64,
    seed: u64,
    success: bool,
    final_pos_err_m: f64,
    final_ori_err_deg: f64,
    total_cost: f64,
    /// Empty for never reached.
    time_to_success_s: Option<f64>,
    violation_pct: f64,
    plan_steps: u64,
    plan_ms_median: f64,
    plan_ms_p99: f64,
    ipc_overhead_pct: f64,
    duration_s: f64,
    wall_s: f64,
    /// `;`-separated domain indices.
    lost_domains: String,
    initial_x: f64,
    initial_y: f64,
    initial_yaw: f64,
    target_x: f64,
    target_y: f64,
    target_yaw: f64,
}

/// One row per episode; floats in Rust's shortest round-trip form.
fn episodes_csv(suite: &Suite, records: &[EpisodeRecord]) -> anyhow::Result<Vec<u8>> {
    let mut w = csv::Writer::from_writer(Vec::new());
    for r in records {
        let Some(cell) = suite.cell(&r.cell) else { continue };
        let s = &r.summary;
        w.serialize(EpisodeRow {
            suite: &r.suite,
            cell: &r.cell,
            label: &cell.label,
            group: cell.group(suite.report.group_by),
            controller: s.controller,
            object: s.object.label(),
            condition: s.condition,
            domains: s.domains,
            risk: s.risk,
            backend: &s.backend,
            episode_index: r.episode_index,
            seed: s.seed,
            success: s.success,
            final_pos_err_m: s.final_pos_err_m,
            final_ori_err_deg: s.final_ori_err_deg,
            total_cost: s.total_cost,
            time_to_success_s: s.time_to_success_s,
            violation_pct: s.violation_pct,
            plan_steps: s.plan_steps,
            plan_ms_median: s.plan_ms_median,
            plan_ms_p99: s.plan_ms_p99,
            ipc_overhead_pct: s.ipc_overhead_pct,
            duration_s: s.duration_s,
            wall_s: s.wall_s,
            lost_domains: s.lost_domains.iter().map(|d| d.to_string()).collect::<Vec<_>>().join(";"),
            initial_x: s.initial_pose[0],
            initial_y: s.initial_pose[1],
            initial_yaw: s.initial_pose[2],
            target_x: s.target_pose[0],
            target_y: s.target_pose[1],
            target_yaw: s.target_pose[2],
        })?;
    }
    w.into_inner().map_err(|e| anyhow::anyhow!("{e}"))
}
