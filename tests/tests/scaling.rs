//! `pgcem scaling` measures every backend layout (in process, iceoryx2, Zenoh; W; threads)
//! and `pgcem scaling-model` fits, checks and projects from its CSV; bad input gets one line.

use std::process::Command;

use pgcem_e2e::release_bin;

fn pgcem(args: &[&str]) -> std::process::Output {
    Command::new(release_bin("pgcem")).args(args).output().unwrap()
}

#[test]
fn a_small_study_has_a_row_per_layout_and_the_model_reads_it() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("scaling");
    let o = pgcem(&[
        "scaling",
        "--domains",
        "1,2",
        "--samples",
        "4,8",
        "--horizon",
        "2",
        "--repeats",
        "1",
        "--workers",
        "1,2",
        "--threads",
        "1,0",
        "--out",
        out.to_str().unwrap(),
    ]);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "pgcem scaling failed: {stderr}");
    let mut r = csv::Reader::from_path(out.join("scaling.csv")).unwrap();
    let header: Vec<String> = r.headers().unwrap().iter().map(String::from).collect();
    let rows: Vec<csv::StringRecord> = r.records().map(Result::unwrap).collect();
    let col =
        |row: &csv::StringRecord, name: &str| row[header.iter().position(|h| h == name).unwrap()].to_string();
    // 2 D x 2 N x (2 in-process thread counts + 2 W x 2 transports)
    assert_eq!(rows.len(), 2 * 2 * 6);
    for backend in ["in-process", "iceoryx2", "zenoh"] {
        assert_eq!(rows.iter().filter(|r| col(r, "backend") == backend).count(), 8, "{backend}");
    }
    for row in &rows {
        let (d, w, n) = (
            col(row, "domains").parse::<usize>().unwrap(),
            col(row, "workers_per_domain").parse::<usize>().unwrap(),
            col(row, "n_samples").parse::<usize>().unwrap(),
        );
        let plan: usize = col(row, "plan_frame_bytes").parse().unwrap();
        let results: usize = col(row, "result_frame_bytes").parse().unwrap();
        // the residuals of N x T x 7 f32 are in the plan frame, 2 f64 per sample in the results
        assert!(plan > 4 * n * 2 * 7 && plan < 4 * n * 2 * 7 + 8192, "{row:?}");
        assert!(results >= 16 * n * d && results < 16 * n * d + 512 * d * w, "{row:?}");
        let transport = col(row, "transport_ms_median");
        if col(row, "backend") == "in-process" {
            assert_eq!(w, 1);
            assert!(transport.is_empty(), "{row:?}");
        } else {
            let t: f64 = transport.parse().unwrap();
            assert!(t.is_finite() && t >= 0.0, "{row:?}");
            // W workers per domain, each on max(1, cores / (D W)) threads
            let cores: usize = col(row, "cores").parse().unwrap();
            assert_eq!(col(row, "threads").parse::<usize>().unwrap(), (cores / (d * w)).max(1));
        }
        assert!(col(row, "plan_ms_median").parse::<f64>().unwrap() > 0.0);
    }
    assert!(out.join("scaling.png").is_file());

    let md = dir.path().join("model.md");
    let o = pgcem(&[
        "scaling-model",
        "--csv",
        out.join("scaling.csv").to_str().unwrap(),
        "--out",
        md.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "pgcem scaling-model failed: {}", String::from_utf8_lossy(&o.stderr));
    let text = std::fs::read_to_string(&md).unwrap();
    assert!(text.contains("physics steps/s per core"), "{text}");
    assert!(text.contains("## The model against the measured rows"), "{text}");
    assert_eq!(text.matches("| iceoryx2 | ").count(), 8, "a check row per measured iceoryx2 row: {text}");
    for d in [1, 4] {
        assert!(text.contains(&format!("## Projected: D = {d}, N = 96")), "{text}");
    }
    // one projection row per host count, one cell per core count
    let h8 = text.lines().find(|l| l.starts_with("| 8 |")).unwrap();
    assert_eq!(h8.matches(" ms / ").count(), 4, "{h8}");
}

#[test]
fn bad_input_is_refused_in_one_line() {
    let o =
        pgcem(&["scaling", "--backends", "in-process,carrier-pigeon", "--out", "/tmp/pgcem-never-written"]);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success());
    assert!(stderr.contains("unknown backend \"carrier-pigeon\""), "{stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert!(!std::path::Path::new("/tmp/pgcem-never-written").exists());

    let dir = tempfile::tempdir().unwrap();
    let csv = dir.path().join("scaling.csv");
    std::fs::write(&csv, "backend,domains\nin-process,one\n").unwrap();
    let o = pgcem(&["scaling-model", "--csv", csv.to_str().unwrap()]);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success());
    assert!(stderr.contains("scaling.csv: row 2"), "{stderr}");
    assert_eq!(stderr.trim().lines().count(), 1, "{stderr}");
}
