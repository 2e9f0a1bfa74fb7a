//! `deploy/cluster.py`: a run across hosts from a cluster file, over Zenoh. Both
//! "hosts" here are this machine (`ssh = "local"`), on loopback TCP; the ssh form is
//! checked through `--dry-run`.

use std::path::Path;
use std::process::Command;

use pgcem_e2e::harness::free_tcp_port;
use pgcem_e2e::{release_bin as bin, release_dir, repo_root as repo};

fn cluster_file(dir: &Path, hosts: &str, out: &Path, port: u16) -> std::path::PathBuf {
    let text = format!(
        r#"
[planner]
listen = "tcp/127.0.0.1:{port}"
address = "tcp/127.0.0.1:{port}"
domains = 2
workers_per_domain = 1
args = ["--controller", "cem", "--risk", "average", "--seed", "11", "--duration", "0.2", "--out", "{}"]
{hosts}
"#,
        out.display()
    );
    let path = dir.join("cluster.toml");
    std::fs::write(&path, text).unwrap();
    path
}

const TWO_LOCAL_HOSTS: &str = r#"
[[hosts]]
name = "a"
ssh = "local"
workers = 1
threads = 1

[[hosts]]
name = "b"
ssh = "local"
workers = 1
threads = 1
"#;

fn cluster(file: &Path, extra: &[&str]) -> std::process::Output {
    bin("pgcem");
    bin("pgcem-worker");
    Command::new("python3")
        .arg(repo().join("deploy/cluster.py"))
        .arg(file)
        .args(extra)
        .env("PGCEM_BIN_DIR", release_dir())
        .output()
        .unwrap()
}

#[test]
fn a_cluster_file_runs_an_episode_over_zenoh() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("episode");
    let file = cluster_file(dir.path(), TWO_LOCAL_HOSTS, &out, free_tcp_port());
    let run = cluster(&file, &[]);
    let log = String::from_utf8_lossy(&run.stderr);
    assert!(run.status.success(), "{log}");
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["backend"], "zenoh");
    assert_eq!(summary["domains"], 2);
    assert_eq!(summary["plan_steps"], 10);
    assert_eq!(log.matches("exiting (planner finished)").count(), 2, "{log}");
}

#[test]
fn remote_hosts_get_an_ssh_command_with_the_planners_address() {
    let dir = tempfile::tempdir().unwrap();
    let hosts = r#"
[[hosts]]
name = "node-a"
ssh = "me@node-a"
repo = "/srv/pgcem"
workers = 2
threads = 8
worker_args = ["--policy", "/data/prior v3.safetensors"]
"#;
    let file = cluster_file(dir.path(), hosts, &dir.path().join("o"), 7447);
    let run = cluster(&file, &["--dry-run", "--run-id", "c1"]);
    let text = String::from_utf8_lossy(&run.stdout);
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    let workers: Vec<&str> = text.lines().filter(|l| l.starts_with("worker on node-a")).collect();
    assert_eq!(workers.len(), 2, "{text}");
    for (d, line) in workers.iter().enumerate() {
        assert!(line.contains("ssh -o BatchMode=yes me@node-a"), "{line}");
        assert!(
            line.contains("cd /srv/pgcem && exec target/release/pgcem-worker --transport zenoh"),
            "{line}"
        );
        assert!(
            line.contains(&format!("--connect tcp/127.0.0.1:7447 --run-id c1 --domain {d} --threads 8")),
            "{line}"
        );
        assert!(line.contains("'/data/prior v3.safetensors'"), "the path with a space is quoted: {line}");
    }
    assert!(text.contains("planner: ") && text.contains("--backend zenoh --run-id c1 --domains 2"), "{text}");
}

#[test]
fn a_cluster_file_whose_hosts_do_not_add_up_is_refused_before_anything_starts() {
    let dir = tempfile::tempdir().unwrap();
    let one_host = "[[hosts]]\nname = \"a\"\nssh = \"local\"\nworkers = 1\n";
    let file = cluster_file(dir.path(), one_host, &dir.path().join("o"), 7447);
    let run = cluster(&file, &[]);
    assert_eq!(run.status.code(), Some(64));
    let err = String::from_utf8_lossy(&run.stderr);
    assert!(
        err.contains("the hosts run 1 workers in all; the planner needs domains x workers_per_domain = 2"),
        "{err}"
    );
}

/// `deploy/cluster.py FILE` with `PGCEM_BIN_DIR=bin_dir`: (exit code, stderr).
fn cluster_with_bin_dir(file: &Path, bin_dir: &Path) -> (Option<i32>, String) {
    let out = Command::new("python3")
        .arg(repo().join("deploy/cluster.py"))
        .arg(file)
        .env("PGCEM_BIN_DIR", bin_dir)
        .output()
        .unwrap();
    (out.status.code(), String::from_utf8_lossy(&out.stderr).into_owned())
}

#[test]
fn broken_cluster_files_and_paths_are_refused_with_one_line_each() {
    bin("pgcem");
    bin("pgcem-worker");
    let dir = tempfile::tempdir().unwrap();
    let o = dir.path().join("o");
    let host = |extra: &str| {
        format!(
            "[[hosts]]\nname = \"a\"\nssh = \"local\"\nworkers = 1\n{extra}\n\
             [[hosts]]\nname = \"b\"\nssh = \"local\"\nworkers = 1\n"
        )
    };
    let missing = dir.path().join("no-such-folder");
    let cases: Vec<(String, std::path::PathBuf, Vec<String>)> = vec![
        // a local host whose bin folder does not exist
        (host("bin = \"no/such/bin\""), release_dir(), vec!["host a".into(), "pgcem-worker".into()]),
        // a local host whose checkout does not exist
        (
            host(&format!("repo = \"{}\"", missing.display())),
            release_dir(),
            vec!["host a".into(), missing.display().to_string()],
        ),
        // a wrong PGCEM_BIN_DIR
        (host(""), missing.clone(), vec!["PGCEM_BIN_DIR".into(), missing.display().to_string()]),
        // workers that are no number
        (
            host("").replacen("workers = 1", "workers = \"one\"", 1),
            release_dir(),
            vec!["workers".into(), "\"one\"".into()],
        ),
    ];
    for (i, (hosts, bin_dir, needles)) in cases.iter().enumerate() {
        let sub = dir.path().join(format!("case{i}"));
        std::fs::create_dir(&sub).unwrap();
        let file = cluster_file(&sub, hosts, &o, free_tcp_port());
        let (code, err) = cluster_with_bin_dir(&file, bin_dir);
        one_cluster_error(code, &err, needles);
    }
    // domains = "two"
    let file = cluster_file(dir.path(), TWO_LOCAL_HOSTS, &o, 7447);
    let text = std::fs::read_to_string(&file).unwrap().replace("domains = 2", "domains = \"two\"");
    std::fs::write(&file, text).unwrap();
    let (code, err) = cluster_with_bin_dir(&file, &release_dir());
    one_cluster_error(code, &err, &["planner.domains".into(), "\"two\"".into()]);
    assert!(!o.exists(), "nothing ran");
}

fn one_cluster_error(code: Option<i32>, err: &str, needles: &[String]) {
    let lines: Vec<&str> = err.lines().filter(|l| !l.trim().is_empty()).collect();
    assert_eq!(lines.len(), 1, "one line, not a traceback:\n{err}");
    assert!(lines[0].starts_with("cluster.py: error: "), "{err}");
    for n in needles {
        assert!(lines[0].contains(n.as_str()), "{n:?} missing from: {err}");
    }
    assert_eq!(code, Some(64), "{err}");
}
