//! `pgcem fit-value` writes a value file and its report; an episode plans with it as
//! phi(x_T), the same bits in process and over iceoryx2 worker processes.

use std::process::Command;

use pgcem_e2e::release_bin;

#[test]
fn a_fitted_value_plans_the_same_episode_in_process_and_over_iceoryx2() {
    let dir = tempfile::tempdir().unwrap();
    let value = dir.path().join("v.safetensors");
    let o = Command::new(release_bin("pgcem"))
        .args([
            "fit-value",
            "--episodes",
            "6",
            "--holdout",
            "2",
            "--steps",
            "40",
            "--tail",
            "10",
            "--epochs",
            "2",
        ])
        .args(["--hidden", "16", "--out", value.to_str().unwrap()])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "fit-value failed: {stderr}");
    assert!(value.is_file());
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("v.report/report.json")).unwrap())
            .unwrap();
    // 4 training episodes x 40 steps, 2 held out
    assert_eq!(report["report"]["train_pairs"], 160);
    assert_eq!(report["report"]["holdout_pairs"], 80);
    assert!(std::fs::read_to_string(dir.path().join("v.report/calibration.csv"))
        .unwrap()
        .starts_with("decile,"));

    let config = dir.path().join("value.toml");
    std::fs::write(
        &config,
        format!(
            "[cost]\nterminal = \"value\"\nvalue_weight = 0.5\nvalue_file = {:?}\n",
            value.to_str().unwrap()
        ),
    )
    .unwrap();
    let default = dir.path().join("default.toml");
    std::fs::write(&default, "").unwrap();
    let run = |config: &std::path::Path, backend: &str, out: &str| {
        Command::new(release_bin("pgcem"))
            .args([
                "episode",
                "--config",
                config.to_str().unwrap(),
                "--controller",
                "pg-cem",
                "--duration",
                "0.1",
            ])
            .args(["--seed", "3", "--backend", backend, "--out", dir.path().join(out).to_str().unwrap()])
            .output()
            .unwrap()
    };
    let total_cost = |out: &str| -> f64 {
        let s: serde_json::Value = serde_json::from_str(
            &std::fs::read_to_string(dir.path().join(out).join("summary.json")).unwrap(),
        )
        .unwrap();
        s["total_cost"].as_f64().unwrap()
    };
    let o = run(&config, "in-process", "ep");
    assert!(o.status.success(), "episode with the value failed: {}", String::from_utf8_lossy(&o.stderr));
    let o = run(&default, "in-process", "ep-task");
    assert!(o.status.success(), "episode without the value failed: {}", String::from_utf8_lossy(&o.stderr));
    // the same seed plans other actions when phi(x_T) is the value's
    assert_ne!(total_cost("ep"), total_cost("ep-task"));
    let o = run(&config, "iceoryx2", "ep2");
    assert!(
        o.status.success(),
        "episode with the value over iceoryx2 failed: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert_eq!(
        total_cost("ep2").to_bits(),
        total_cost("ep").to_bits(),
        "the workers' V differs from the planner's"
    );
}
