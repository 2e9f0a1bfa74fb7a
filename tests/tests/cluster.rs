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
