//! Suites, the resumable / shardable runner and the report, with a fake episode runner.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::Arc;

use pgcem_eval::metrics::CellMetrics;
use pgcem_eval::runner::{read_records, PolicyRecord, EPISODES_FILE, RUN_FILE};
use pgcem_eval::suite::{apply_overrides, episode_seed, TargetSampling};
use pgcem_eval::{report, run_suite, EpisodeSpec, RunOptions, Shard, Suite};
use pgcem_planner::condition::Condition;
use pgcem_planner::config::{ControllerKind, RiskKind};
use pgcem_planner::summary::EpisodeSummary;

fn suites_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/suites")
}

/// A deterministic fake episode: errors grow with the episode index; the
/// first three episodes of every cell succeed.
fn fake_episode(spec: &EpisodeSpec) -> EpisodeSummary {
    let i = spec.episode_index as f64;
    EpisodeSummary {
        controller: spec.controller,
        object: spec.object.clone(),
        condition: spec.condition,
        domains: spec.domains,
        risk: spec.risk,
        backend: "fake".into(),
        engine: "MuJoCo 2.2.2 (euler-bias)".into(),
        seed: spec.seed,
        success: spec.episode_index < 3,
        final_pos_err_m: 0.01 * (i + 1.0),
        final_ori_err_deg: 2.0 * (i + 1.0),
        total_cost: 100.0 * (i + 1.0),
        time_to_success_s: (spec.episode_index < 3).then_some(1.0 + i),
        violation_pct: if spec.controller == ControllerKind::PgCem { 50.0 } else { 0.0 },
        plan_steps: 10,
        plan_ms_median: 5.0,
        plan_ms_p99: 9.0,
        ipc_overhead_pct: 1.0,
        duration_s: spec.duration_s.unwrap_or(2.0),
        lost_domains: vec![],
        missed_steps: vec![],
        pos_err_trace: vec![0.2, 0.1 + 0.01 * i, 0.01 * (i + 1.0)],
        ori_err_trace: vec![40.0, 20.0, 2.0 * (i + 1.0)],
        trace_dt_s: 0.5,
        initial_pose: [0.5 + 0.01 * i, -0.1 + 0.02 * i, 0.3],
        target_pose: [0.6 + 0.02 * i, 0.22 - 0.01 * i, 0.7],
        wall_s: 0.1,
        realtime: None,
    }
}

const SMALL_SUITE: &str = r#"
name = "small"
planner_config = "planner.toml"
seed = 1234567
episodes = 5
target_sampling = "near-boundary"

[workspace]
x_min = 0.35
x_max = 0.75
y_min = -0.25
y_max = 0.25

[report]
violation_row = true
plots = ["success-bars", "error-traces", "workspace"]

[[cells]]
controller = ["policy", "pg-cem"]
"#;

fn small_suite() -> Suite {
    Suite::from_toml(SMALL_SUITE, Path::new("/cfg")).unwrap()
}

fn quiet(episodes: Option<u64>, shard: Option<Shard>) -> RunOptions {
    RunOptions { episodes, shard, jobs: 2, command_line: vec!["test".into()], ..Default::default() }
}

#[test]
fn eval_suite_files_load() {
    let expect = [
        ("performance", 3, 1),
        ("geometry", 8, 2), // 3 planners x 2 objects, plus the T-block at 1.0 s for CEM and PG-CEM
        ("robustness", 15, 5),
        ("domain-randomization", 25, 5),
        ("constraints", 3, 1),
    ];
    for (name, cells, groups) in expect {
        let suite =
            Suite::load(suites_dir().join(format!("{name}.toml"))).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_eq!(suite.name, name);
        assert_eq!(suite.episodes, 100, "{name}: the paper's 100 episodes");
        assert_eq!(suite.cells.len(), cells, "{name}");
        assert_eq!(suite.groups().len(), groups, "{name}");
        assert!(
            suite.planner_config.ends_with("suites/../default.toml"),
            "{name}: {:?}",
            suite.planner_config
        );
        // The committed experiments ran with the first cloned prior: pinned, and shipped.
        let pin = suite.policy.as_deref().unwrap_or_else(|| panic!("{name}: no policy pin"));
        assert!(
            pin.ends_with("assets/policy/push_prism_bc1.safetensors") && pin.is_file(),
            "{name}: {pin:?}"
        );
    }
    let dr = Suite::load(suites_dir().join("domain-randomization.toml")).unwrap();
    assert_eq!(
        dr.labels(),
        [
            "PG-CEM",
            "PG-CEM DR + AVERAGE",
            "PG-CEM DR + CVAR",
            "PG-CEM DR + WORST-CASE",
            "PG-CEM DR + EXP-WEIGHT"
        ]
    );
    assert!(dr.cells.iter().all(|c| (c.domains == 1) == (c.risk == RiskKind::Nominal)));
    let constraints = Suite::load(suites_dir().join("constraints.toml")).unwrap();
    assert_eq!(constraints.target_sampling, TargetSampling::NearBoundary);
    assert!(constraints.workspace.is_some() && constraints.report.violation_row);
    assert_eq!(constraints.boundary_band, None, "the near-boundary suite keeps the default band");
    let wide = Suite::load(suites_dir().join("constraints-wide.toml")).unwrap();
    assert_eq!(wide.target_sampling, TargetSampling::NearBoundary);
    let band = wide.boundary_band.expect("a band");
    assert!(band.outside_m >= 0.10 && band.outside_m > band.inside_m, "{band:?}");
    let spec = wide.episode_spec(&wide.cells[0], 0, None);
    assert_eq!(spec.boundary_band, Some(band));
    let robustness = Suite::load(suites_dir().join("robustness.toml")).unwrap();
    assert!(robustness.cells.iter().all(|c| c.domains == 1 && c.condition != Condition::Nominal));
}

#[test]
fn eval_suite_expands_lists_and_rejects_bad_cells() {
    let suite = small_suite();
    assert_eq!(suite.planner_config, Path::new("/cfg/planner.toml"));
    assert_eq!(suite.policy, None, "no pin: the shipped prior");
    let pinned =
        Suite::from_toml(&format!("policy = \"../p/old.safetensors\"\n{SMALL_SUITE}"), Path::new("/cfg"))
            .unwrap();
    assert_eq!(pinned.policy.as_deref(), Some(Path::new("/cfg/../p/old.safetensors")));
    let ids: Vec<&str> = suite.cells.iter().map(|c| c.id.as_str()).collect();
    assert_eq!(ids, ["policy:prism:nominal:d1:nominal", "pg-cem:prism:nominal:d1:nominal"]);
    assert_eq!(suite.labels(), ["Policy", "PG-CEM"]);

    let with_cells = |cells: &str| format!("name = \"x\"\nplanner_config = \"p.toml\"\nseed = 1\n{cells}");
    let bad = [
        ("[[cells]]\ncontroller = \"mppi\"", "unknown controller"),
        ("[[cells]]\ncontroller = \"pg-cem\"\ndomains = 4", "risk aggregator"),
        ("[[cells]]\ncontroller = \"policy\"\ndomains = 2\nrisk = \"cvar\"", "domains must be 1"),
        ("[[cells]]\ncontroller = \"cem\"\ncondition = \"icy\"", "unknown condition"),
        ("[[cells]]\ncontroller = [\"cem\", \"cem\"]", "variant"),
        ("[[cells]]\ncontroller = [\"cem\", \"pg-cem\"]\nlabel = \"same\"", "label"),
        ("target_sampling = \"near-boundary\"\n[[cells]]\ncontroller = \"cem\"", "workspace"),
        ("episodes = 0\n[[cells]]\ncontroller = \"cem\"", "episodes"),
        ("[boundary_band]\ninside_m = 0.05\noutside_m = 0.15\n[[cells]]\ncontroller = \"cem\"", "near-boundary"),
        (
            "target_sampling = \"near-boundary\"\n[workspace]\nx_min = 0.3\nx_max = 0.7\ny_min = -0.2\ny_max = 0.2\n\
             [boundary_band]\ninside_m = -0.01\noutside_m = 0.15\n[[cells]]\ncontroller = \"cem\"",
            "boundary band",
        ),
        ("cells = []", "no [[cells]]"),
    ];
    for (text, needle) in bad {
        let err = Suite::from_toml(&with_cells(text), Path::new(".")).unwrap_err().to_string();
        assert!(err.contains(needle), "{text:?}: {err}");
    }
    let typo = Suite::from_toml(&with_cells("[[cells]]\ncontroler = \"cem\""), Path::new(".")).unwrap_err();
    assert!(typo.to_string().contains("controler"), "{typo}");
}

#[test]
fn eval_episode_seeds_are_splitmix64_outputs_shared_by_all_cells() {
    // Published SplitMix64 outputs for the start value 1234567.
    assert_eq!(episode_seed(1234567, 0), 6457827717110365317);
    assert_eq!(episode_seed(1234567, 1), 3203168211198807973);
    assert_eq!(episode_seed(1234567, 2), 9817491932198370423);
    assert_eq!(episode_seed(0, 0), 0xE220_A839_7B1D_CDAF);
    let suite = small_suite();
    let a = suite.episode_spec(&suite.cells[0], 2, None);
    let b = suite.episode_spec(&suite.cells[1], 2, Some(3.0));
    assert_eq!(a.seed, b.seed);
    assert_eq!(a.seed, 9817491932198370423);
    assert_eq!((a.duration_s, b.duration_s), (None, Some(3.0)));
    assert_eq!(a.workspace, suite.workspace);
}

#[test]
fn eval_overrides_merge_deeply() {
    let mut base: toml::Table = toml::from_str("[cem]\nn = 96\nsigma = 0.1\n[cost]\nw = [1, 2]").unwrap();
    let over: toml::Table = toml::from_str("[cem]\nsigma = 0.2\n[cost]\nw = [3]\n[new]\nk = true").unwrap();
    apply_overrides(&mut base, &over);
    let want: toml::Table =
        toml::from_str("[cem]\nn = 96\nsigma = 0.2\n[cost]\nw = [3]\n[new]\nk = true").unwrap();
    assert_eq!(base, want);
}

#[test]
fn eval_shard_parses() {
    assert_eq!("1/2".parse::<Shard>(), Ok(Shard { index: 1, count: 2 }));
    for bad in ["2/2", "0/0", "a/2", "1", "-1/2"] {
        assert!(bad.parse::<Shard>().is_err(), "{bad}");
    }
    let s = Shard { index: 1, count: 3 };
    assert_eq!((0..7).filter(|&i| s.owns(i)).collect::<Vec<_>>(), [1, 4]);
}

#[test]
fn eval_resumed_run_skips_finished_episodes() {
    let dir = tempfile::tempdir().unwrap();
    let suite = small_suite();
    let calls = AtomicUsize::new(0);
    let counting = |spec: &EpisodeSpec| {
        calls.fetch_add(1, Ordering::SeqCst);
        Ok(fake_episode(spec))
    };
    let out = run_suite(&suite, dir.path(), &quiet(Some(3), None), &counting).unwrap();
    assert_eq!((out.planned, out.skipped, out.completed), (6, 0, 6));
    assert_eq!(calls.load(Ordering::SeqCst), 6);

    // Nothing left to do.
    let out = run_suite(&suite, dir.path(), &quiet(Some(3), None), &counting).unwrap();
    assert_eq!((out.skipped, out.completed), (6, 0));
    assert_eq!(calls.load(Ordering::SeqCst), 6);

    // A crash while appending leaves half a line: it is cut off, and only the
    // new episodes (index 3 of both cells) run.
    let episodes = dir.path().join(EPISODES_FILE);
    let mut text = std::fs::read_to_string(&episodes).unwrap();
    text.push_str("{\"suite\":\"small\",\"cell\":\"pol");
    std::fs::write(&episodes, text).unwrap();
    let out = run_suite(&suite, dir.path(), &quiet(Some(4), None), &counting).unwrap();
    assert_eq!((out.skipped, out.completed), (6, 2));
    assert_eq!(calls.load(Ordering::SeqCst), 8);
    let (records, intact) = read_records(&episodes).unwrap();
    assert_eq!(records.len(), 8);
    assert_eq!(intact, std::fs::metadata(&episodes).unwrap().len());
    let mut keys: Vec<(String, u64)> = records.iter().map(|r| (r.cell.clone(), r.episode_index)).collect();
    keys.sort();
    keys.dedup();
    assert_eq!(keys.len(), 8, "no episode recorded twice");
    // Lines are the summary keys plus cell and episode_index, flat.
    let line: serde_json::Value =
        serde_json::from_str(std::fs::read_to_string(&episodes).unwrap().lines().next().unwrap()).unwrap();
    for key in ["cell", "episode_index", "suite", "final_pos_err_m", "pos_err_trace", "seed"] {
        assert!(line.get(key).is_some(), "missing {key}");
    }
    let run: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join(RUN_FILE)).unwrap()).unwrap();
    assert_eq!(run["command_line"][0], "test");
    assert!(run["machine"]["nproc"].as_u64().unwrap() >= 1);
    assert!(run["wall_s"].as_f64().is_some());
    assert!(run["policy"].is_null(), "no prior given");
    // The prior a run used is recorded with its checksum.
    let policy = PolicyRecord { path: "assets/policy/p.safetensors".into(), checksum: "00ff".into() };
    run_suite(&suite, dir.path(), &RunOptions { policy: Some(policy), ..quiet(Some(4), None) }, &counting)
        .unwrap();
    let run: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join(RUN_FILE)).unwrap()).unwrap();
    assert_eq!(
        (run["policy"]["path"].as_str(), run["policy"]["checksum"].as_str()),
        (Some("assets/policy/p.safetensors"), Some("00ff"))
    );
}

#[test]
fn eval_failed_episode_is_retried_on_resume() {
    let dir = tempfile::tempdir().unwrap();
    let suite = small_suite();
    let failing = |spec: &EpisodeSpec| {
        if spec.episode_index == 1 && spec.controller == ControllerKind::PgCem {
            anyhow::bail!("worker died")
        }
        Ok(fake_episode(spec))
    };
    let opts = RunOptions { keep_going: true, ..quiet(Some(3), None) };
    let err = run_suite(&suite, dir.path(), &opts, &failing).unwrap_err().to_string();
    assert!(err.contains("1 episode(s) failed") && err.contains("worker died"), "{err}");
    let calls = AtomicUsize::new(0);
    let counting = |spec: &EpisodeSpec| {
        calls.fetch_add(1, Ordering::SeqCst);
        assert_eq!((spec.episode_index, spec.controller.as_str()), (1, "pg-cem"));
        Ok(fake_episode(spec))
    };
    run_suite(&suite, dir.path(), &quiet(Some(3), None), &counting).unwrap();
    assert_eq!(calls.load(Ordering::SeqCst), 1);
}

#[test]
fn eval_interrupt_records_the_run_and_drops_the_episode_in_flight() {
    let dir = tempfile::tempdir().unwrap();
    let suite = small_suite();
    let flag = Arc::new(AtomicBool::new(false));
    let calls = AtomicUsize::new(0);
    // The third episode is in flight when the signal comes: it sees the flag
    // and ends with an error, as the CLI's episodes do.
    let interrupted_third = |spec: &EpisodeSpec| {
        if calls.fetch_add(1, Ordering::SeqCst) == 2 {
            flag.store(true, Ordering::SeqCst);
            anyhow::bail!("interrupted at step 7")
        }
        Ok(fake_episode(spec))
    };
    let opts = RunOptions { jobs: 1, interrupt: Some(flag.clone()), ..quiet(Some(3), None) };
    let err = run_suite(&suite, dir.path(), &opts, &interrupted_third).unwrap_err().to_string();
    assert!(err.contains("interrupted") && err.contains("resume"), "{err}");
    assert_eq!(calls.load(Ordering::SeqCst), 3, "no episode starts after the interrupt");
    let run: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join(RUN_FILE)).unwrap()).unwrap();
    assert_eq!(run["interrupted"], true);
    assert_eq!((run["completed"].as_u64(), run["dropped"].as_u64()), (Some(2), Some(1)));
    assert_eq!((run["not_started"].as_u64(), run["failed"].as_array().map(Vec::len)), (Some(3), Some(0)));
    let (records, _) = read_records(&dir.path().join(EPISODES_FILE)).unwrap();
    assert_eq!(records.len(), 2, "the dropped episode is not recorded");

    // Resume runs the dropped episode and the three never started.
    let resumed = AtomicUsize::new(0);
    let counting = |spec: &EpisodeSpec| {
        resumed.fetch_add(1, Ordering::SeqCst);
        Ok(fake_episode(spec))
    };
    let out = run_suite(&suite, dir.path(), &quiet(Some(3), None), &counting).unwrap();
    assert_eq!((out.skipped, out.completed, out.interrupted), (2, 4, false));
    assert_eq!(resumed.load(Ordering::SeqCst), 4);
}

#[test]
fn eval_resume_refuses_another_seed() {
    let dir = tempfile::tempdir().unwrap();
    let suite = small_suite();
    run_suite(&suite, dir.path(), &quiet(Some(1), None), &|s: &EpisodeSpec| Ok(fake_episode(s))).unwrap();
    let other =
        Suite::from_toml(&SMALL_SUITE.replace("seed = 1234567", "seed = 9"), Path::new("/cfg")).unwrap();
    let err = run_suite(&other, dir.path(), &quiet(Some(1), None), &|s: &EpisodeSpec| Ok(fake_episode(s)))
        .unwrap_err();
    assert!(err.to_string().contains("seed"), "{err}");
}

fn read(dir: &Path, file: &str) -> String {
    std::fs::read_to_string(dir.join("small").join(file)).unwrap()
}

#[test]
fn eval_sharded_run_merged_equals_unsharded() {
    let root = tempfile::tempdir().unwrap();
    let suite = small_suite();
    let fake = |s: &EpisodeSpec| Ok(fake_episode(s));
    let (a, b, whole) = (root.path().join("a"), root.path().join("b"), root.path().join("whole"));
    let out_a = run_suite(&suite, &a, &quiet(None, Some(Shard { index: 0, count: 2 })), &fake).unwrap();
    let out_b = run_suite(&suite, &b, &quiet(None, Some(Shard { index: 1, count: 2 })), &fake).unwrap();
    assert_eq!((out_a.completed, out_b.completed), (6, 4)); // episodes 0, 2, 4 and 1, 3 of two cells
    run_suite(&suite, &whole, &quiet(None, None), &fake).unwrap();

    let (merged, single) = (root.path().join("report-merged"), root.path().join("report-single"));
    let m = report(&[a.clone(), b.clone()], &merged).unwrap();
    report(std::slice::from_ref(&whole), &single).unwrap();
    assert_eq!(m.suites[0].episodes, 10);
    for file in ["episodes.csv", "report.md", "metrics.json", "episodes.json"] {
        assert_eq!(read(&merged, file), read(&single, file), "{file} differs");
    }
    // Overlapping folders are deduplicated by (cell, episode_index).
    let dup = root.path().join("report-dup");
    let d = report(&[a, whole, b], &dup).unwrap();
    assert_eq!((d.suites[0].episodes, d.suites[0].duplicates), (10, 10));
    assert_eq!(read(&dup, "episodes.csv"), read(&single, "episodes.csv"));
}

#[test]
fn eval_report_leaves_out_groups_without_episodes() {
    let toml = "name = \"small\"\nplanner_config = \"planner.toml\"\nseed = 5\nepisodes = 2\n\n[report]\n\
                group_by = \"object\"\nplots = [\"success-bars\"]\n\n[[cells]]\ncontroller = \"pg-cem\"\n\
                object = [\"prism\", \"cube\", \"tblock\"]\n";
    let suite = Suite::from_toml(toml, Path::new("/cfg")).unwrap();
    assert_eq!(suite.groups(), ["prism", "cube", "tblock"]);
    let root = tempfile::tempdir().unwrap();
    let run = root.path().join("run");
    let only_cube = RunOptions { cells: vec![suite.cells[1].id.clone()], ..quiet(None, None) };
    run_suite(&suite, &run, &only_cube, &|s: &EpisodeSpec| Ok(fake_episode(s))).unwrap();
    let out = root.path().join("report");
    report(&[run], &out).unwrap();
    let md = read(&out, "report.md");
    let headings: Vec<&str> = md.lines().filter(|l| l.starts_with("## ")).collect();
    assert_eq!(headings, ["## cube"], "{md}");
    assert!(md.contains("No episodes yet (not reported): prism, tblock."), "{md}");
    assert!(md.contains("| Episodes (n) | 2 |"), "{md}");
}

#[test]
fn eval_report_writes_tables_and_figures() {
    let root = tempfile::tempdir().unwrap();
    let suite = small_suite();
    let run = root.path().join("run");
    run_suite(&suite, &run, &quiet(None, None), &|s: &EpisodeSpec| Ok(fake_episode(s))).unwrap();
    let out = root.path().join("report");
    let outcome = report(&[run], &out).unwrap();
    let dir = out.join("small");
    for file in [
        "report.md",
        "episodes.csv",
        "episodes.json",
        "metrics.json",
        "success_rate.png",
        "error_traces_prism.png",
        "workspace.png",
    ] {
        let path = dir.join(file);
        assert!(outcome.suites[0].files.contains(&path), "{file} not listed");
        let bytes = std::fs::read(&path).unwrap_or_else(|e| panic!("{file}: {e}"));
        if file.ends_with(".png") {
            assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n", "{file} is not a PNG");
            assert!(bytes.len() > 2000, "{file} looks empty");
        }
    }
    let md = read(&out, "report.md");
    // Per cell, episodes 0..4: pos err 0.01..0.05 -> 0.030 (0.020-0.040); ori 2..10 -> 6.0 (4.0-8.0);
    // cost 100..500 -> 300 (200-400); time over the 3 that reached: 1, 2, 3 -> 2.00 (1.50-2.50);
    // success 3/5 = 60.0% with Wilson (23.1-88.2); violation 0 for the policy, 50 for PG-CEM.
    let row = |name: &str| {
        md.lines()
            .find(|l| l.starts_with(&format!("| {name} |")))
            .unwrap_or_else(|| panic!("no {name} row in\n{md}"))
            .to_string()
    };
    assert_eq!(row("Metric"), "| Metric | Policy | PG-CEM |");
    assert_eq!(
        row("Final Pos. Err (m)"),
        "| Final Pos. Err (m) | 0.030 (0.020-0.040) | 0.030 (0.020-0.040) |"
    );
    assert_eq!(row("Final Ori. Err (deg)"), "| Final Ori. Err (deg) | 6.0 (4.0-8.0) | 6.0 (4.0-8.0) |");
    assert_eq!(row("Total Cost"), "| Total Cost | 300 (200-400) | 300 (200-400) |");
    // over all 5, the 2 never-reached at +inf: 1 2 3 inf inf -> 3.00 (2.00-end+)
    assert_eq!(row("Time, all (s)"), "| Time, all (s) | 3.00 (2.00-end+) | 3.00 (2.00-end+) |");
    assert_eq!(
        row("Time, reached (s)"),
        "| Time, reached (s) | 2.00 (1.50-2.50), r=3 | 2.00 (1.50-2.50), r=3 |"
    );
    assert_eq!(row("Constr. Viol. (%)"), "| Constr. Viol. (%) | 0.00 (0.00-0.00) | 50.00 (50.00-50.00) |");
    assert_eq!(row("Success Rate"), "| Success Rate | 60.0% (23.1-88.2) | 60.0% (23.1-88.2) |");
    assert_eq!(row("Episodes (n)"), "| Episodes (n) | 5 | 5 |");

    let csv = read(&out, "episodes.csv");
    let lines: Vec<&str> = csv.lines().collect();
    assert_eq!(lines.len(), 11);
    assert!(lines[0].starts_with("suite,cell,label,group,"));
    assert!(lines[1].starts_with(
        "small,policy:prism:nominal:d1:nominal,Policy,all,policy,prism,nominal,1,nominal,fake,0,"
    ));

    let metrics: Vec<serde_json::Value> = serde_json::from_str(&read(&out, "metrics.json")).unwrap();
    let m: CellMetrics = serde_json::from_value(metrics[1]["metrics"].clone()).unwrap();
    assert_eq!(m.n, 5);
    assert_eq!(m.success.unwrap().successes, 3);
}

#[test]
fn eval_report_rejects_folder_without_suite() {
    let dir = tempfile::tempdir().unwrap();
    let err = report(&[dir.path().to_path_buf()], &dir.path().join("out")).unwrap_err();
    assert!(err.to_string().contains("suite.json"), "{err}");
}

#[test]
fn eval_every_suite_cell_resolves_to_a_valid_planner_config() {
    use pgcem_planner::config::PlannerConfig;
    for entry in std::fs::read_dir(suites_dir()).unwrap() {
        let path = entry.unwrap().path();
        let suite = Suite::load(&path).unwrap();
        for cell in &suite.cells {
            let spec = suite.episode_spec(cell, 0, Some(3.0));
            let text = spec.planner_config_toml().unwrap_or_else(|e| panic!("{}: {e}", cell.id));
            let cfg = PlannerConfig::from_toml_str(&text)
                .unwrap_or_else(|e| panic!("{} / {}: {e}\n{text}", suite.name, cell.id));
            assert_eq!(cfg.planner.controller, cell.controller);
            assert_eq!(cfg.randomization.domains, cell.domains);
            assert_eq!(cfg.randomization.risk, cell.risk);
            assert_eq!(cfg.episode.duration_s, 3.0);
            // an object file is named relative to the repository root, where suites are run
            if let pgcem_worker::assets::ObjectSpec::Path(p) = &cell.object {
                let file = suites_dir().join("../..").join(p);
                assert!(file.is_file(), "{} / {}: no object file {}", suite.name, cell.id, file.display());
            }
            if let Some(w) = suite.workspace {
                assert_eq!(cfg.workspace(), w);
            }
        }
    }
}

#[test]
fn eval_spec_fields_win_over_overrides() {
    let text = r#"
name = "o"
planner_config = "p.toml"
seed = 1
[[cells]]
controller = "cem"
overrides = { planner = { controller = "policy", n_samples = 48 }, cost = { eta = 0.0 } }
"#;
    let suite = Suite::from_toml(text, Path::new(".")).unwrap();
    let spec = suite.episode_spec(&suite.cells[0], 0, None);
    let base: toml::Table = toml::from_str(
        "[planner]\ncontroller = \"pg-cem\"\nn_samples = 96\n[cost]\neta = 0.01\nw_pos = 10.0",
    )
    .unwrap();
    let got = spec.resolve_planner_config(base);
    let want: toml::Table = toml::from_str(
        "[planner]\ncontroller = \"cem\"\nn_samples = 48\n[cost]\neta = 0.0\nw_pos = 10.0\n[randomization]\ndomains = 1\nrisk = \"nominal\"",
    )
    .unwrap();
    assert_eq!(got, want);
}
