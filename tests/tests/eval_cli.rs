//! `pace eval` end to end (virtual time): outputs, resuming, sharing episodes between two
//! names of one configuration, a torn last line, a folder of another configuration,
//! unknown names before anything runs, and Ctrl-C in a child process.

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use clap::Parser as _;

const CHILD_ENV: &str = "PACE_TESTS_EVAL_CLI";

/// Entry point of the child process of the Ctrl-C test (a no-op without the variable).
#[test]
#[ignore = "entry point of the child process, started by the Ctrl-C test"]
fn child_pace_cli() {
    pace_tests::run_pace_child(CHILD_ENV);
}

fn pace(args: &[&str]) -> i32 {
    let argv = std::iter::once("pace").chain(args.iter().copied());
    let cli = pace_executive::cli::Cli::parse_from(argv);
    pace_tests::exit_code_number(pace_executive::cli::run(cli))
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("pace-eval-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn lines(dir: &Path) -> Vec<serde_json::Value> {
    std::fs::read_to_string(dir.join("episodes.jsonl"))
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

#[test]
fn outputs_resume_and_shared_configurations() {
    let d = tmp("resume");
    let out = d.to_str().unwrap();
    let args = [
        "eval",
        "--suite",
        "main",
        "--methods",
        "pace,react",
        "--tasks",
        "0,3",
        "--seeds",
        "42,84",
        "--out",
        out,
        "--quiet",
    ];
    assert_eq!(pace(&args), 0);
    let first = lines(&d);
    assert_eq!(first.len(), 8, "2 methods x 2 tasks x 2 seeds");
    for f in [
        "table-main.md",
        "table-main.csv",
        "stats.md",
        "summary.json",
        "README.md",
        "pareto.svg",
        "pareto.png",
    ] {
        assert!(d.join(f).exists(), "{f} missing");
    }
    let md = std::fs::read_to_string(d.join("table-main.md")).unwrap();
    assert!(md.contains("| PACE (default) | 4 |"), "{md}");
    assert!(
        md.contains("| ↳ paper | 100 | 10 | [5.8, 16.2] | 38.33 ± 9.4"),
        "{md}"
    );
    assert!(md.contains("property of the"), "the simulation label: {md}");
    let csv = std::fs::read_to_string(d.join("table-main.csv")).unwrap();
    let rows: Vec<Vec<&str>> = csv.lines().map(|l| l.split(',').collect()).collect();
    assert_eq!(
        rows.len(),
        5,
        "header, then a measured and a paper row per method: {csv}"
    );
    assert!(rows.iter().all(|r| r.len() == rows[0].len()), "{csv}");
    assert_eq!(rows[1][3], "measured");
    assert_eq!(rows[2][3], "paper");
    let stats = std::fs::read_to_string(d.join("stats.md")).unwrap();
    assert!(stats.contains("| pace vs react | 4 |"), "{stats}");
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["run"]["model"]["profile"], "paper");
    assert_eq!(summary["episodes"][0], 8);
    // Every row carries the method's configuration, the run identity and the commit.
    for r in &first {
        assert_eq!(r["run"]["clock"], "virtual");
        assert!(r["method_config"]["budget"].is_object());
        assert!(!r["commit"].as_str().unwrap().is_empty());
        assert_eq!(r["run_hash"].as_str().unwrap().len(), 16);
    }

    // The same command again: nothing runs, the file is unchanged.
    let before = std::fs::read(d.join("episodes.jsonl")).unwrap();
    assert_eq!(pace(&args), 0);
    assert_eq!(std::fs::read(d.join("episodes.jsonl")).unwrap(), before);

    // `adaptive` is `pace` under another name: it shares the stored episodes.
    let args_b = [
        "eval",
        "--methods",
        "pace,adaptive",
        "--tasks",
        "0,3",
        "--seeds",
        "42,84",
        "--out",
        out,
        "--quiet",
    ];
    assert_eq!(pace(&args_b), 0);
    assert_eq!(lines(&d).len(), 8);
    let md = std::fs::read_to_string(d.join("table-main.md")).unwrap();
    // Not a main-suite method: its row joins the main table under its own name.
    assert!(md.contains("| adaptive | 4 |"), "{md}");

    // Power loss in the middle of the last line: it is dropped and its episode runs again.
    let text = String::from_utf8(before).unwrap();
    let cut = text.len() - text.lines().last().unwrap().len() / 2 - 1;
    std::fs::write(d.join("episodes.jsonl"), &text[..cut]).unwrap();
    assert_eq!(pace(&args), 0);
    let again = lines(&d);
    assert_eq!(again.len(), 8);
    assert_eq!(
        again[7]["metrics"], first[7]["metrics"],
        "virtual time is deterministic"
    );

    // The paper's rows are of the synchronous dataset: none beside asynchronous episodes.
    let a = tmp("async");
    let args_a = [
        "eval",
        "--dataset",
        "asynchronous",
        "--methods",
        "pace",
        "--tasks",
        "0",
        "--seeds",
        "42",
        "--out",
        a.to_str().unwrap(),
        "--quiet",
    ];
    assert_eq!(pace(&args_a), 0);
    let md = std::fs::read_to_string(a.join("table-main.md")).unwrap();
    assert!(
        md.contains("| PACE (default) | 1 |") && !md.contains("↳ paper |"),
        "{md}"
    );
    std::fs::remove_dir_all(&a).unwrap();

    // Another model profile into the same folder is refused, naming the difference.
    let demo = [
        "eval",
        "--methods",
        "pace",
        "--tasks",
        "0",
        "--seeds",
        "42",
        "--profile",
        "demo",
        "--out",
        out,
        "--quiet",
    ];
    assert_eq!(pace(&demo), 1);
    assert_eq!(lines(&d).len(), 8, "nothing mixed in");
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn unknown_names_are_refused_before_anything_runs() {
    for (what, flag, value) in [
        ("suite", "--suite", "mian"),
        ("method", "--methods", "pace,nope"),
        ("task", "--tasks", "pizza"),
        ("seed", "--seeds", "43"),
        ("profile", "--profile", "strong"),
        ("clock", "--clock", "wall"),
        ("rt policy", "--rt", "fast"),
        // Virtual time has no real-time threads to apply a policy to.
        ("rt in virtual time", "--rt", "warn"),
    ] {
        let d = tmp(&format!("unknown-{what}"));
        let code = pace(&["eval", flag, value, "--out", d.to_str().unwrap(), "--quiet"]);
        assert_eq!(code, 1, "{what}");
        assert!(!d.exists(), "{what}: the output folder was created");
    }
}

#[test]
fn ctrl_c_leaves_a_valid_resumable_file() {
    let d = tmp("sigint");
    let out = d.to_str().unwrap().to_string();
    let args = [
        "eval", "--suite", "sweep", "--jobs", "1", "--out", &out, "--quiet",
    ];
    let mut child = Command::new(std::env::current_exe().unwrap())
        .args(["--exact", "child_pace_cli", "--ignored", "--nocapture"])
        .args(["--test-threads", "1"])
        .env(CHILD_ENV, args.join("\x1f"))
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let stderr = child.stderr.take().unwrap();
    let reader = std::thread::spawn(move || {
        BufReader::new(stderr)
            .lines()
            .map_while(Result::ok)
            .collect::<Vec<_>>()
    });
    // Wait until episodes are being stored (the signal handler is installed by then).
    let deadline = Instant::now() + Duration::from_secs(120);
    while std::fs::read_to_string(d.join("episodes.jsonl"))
        .map(|t| t.lines().count())
        .unwrap_or(0)
        < 3
    {
        assert!(Instant::now() < deadline, "no episode stored");
        std::thread::sleep(Duration::from_millis(20));
    }
    // SAFETY: kill(2) on the child's pid, which we own and have not waited for yet.
    unsafe {
        libc::kill(child.id() as i32, libc::SIGINT);
    }
    let status = child.wait().unwrap();
    let err = reader.join().unwrap().join("\n");
    assert_eq!(status.code(), Some(130), "{err}");
    assert!(err.contains("interrupted"), "{err}");
    let stored = lines(&d);
    assert!(stored.len() < 900, "stopped early: {}", stored.len());
    // Resume: only the missing episodes run; the table then covers all 900.
    let code = pace(&[
        "eval",
        "--suite",
        "sweep",
        "--methods",
        "fixed-30",
        "--out",
        &out,
        "--quiet",
    ]);
    assert_eq!(code, 0);
    let done = lines(&d);
    assert!(done.len() >= 100 && done.len() <= stored.len() + 100);
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn real_time_episodes_and_gantt_charts() {
    let d = tmp("real");
    let out = d.to_str().unwrap();
    let args = [
        "eval",
        "--clock",
        "real",
        "--time-scale",
        "0.005",
        "--methods",
        "pace,react",
        "--tasks",
        "0",
        "--seeds",
        "42",
        "--gantt",
        "1",
        "--out",
        out,
        "--quiet",
    ];
    assert_eq!(pace(&args), 0);
    let rows = lines(&d);
    assert_eq!(rows.len(), 2);
    for r in &rows {
        assert_eq!(r["run"]["clock"], "real");
        assert_eq!(r["run"]["time_scale"], 0.005);
        // Real time measures the execution thread's wake-ups.
        assert!(r["metrics"]["jitter_p99_us"].as_f64().unwrap() > 0.0, "{r}");
    }
    for m in ["pace", "react"] {
        let chart = d
            .join("gantt")
            .join(format!("{m}_0_cheese_sandwich_42.svg"));
        let svg = std::fs::read_to_string(&chart).unwrap();
        assert!(svg.starts_with("<svg") && svg.contains("<title>"), "{m}");
    }
    // The same folder in virtual time is another configuration.
    let virt = [
        "eval",
        "--methods",
        "pace",
        "--tasks",
        "0",
        "--seeds",
        "42",
        "--out",
        out,
        "--quiet",
    ];
    assert_eq!(pace(&virt), 1);
    std::fs::remove_dir_all(&d).unwrap();
}

/// Two real-time workers under `--rt warn` run their execution threads on cores of their
/// own (on a machine with at least two cores).
#[test]
fn real_time_workers_get_execution_cores_of_their_own() {
    if pace_drivers::rt::online_cores() < 2 {
        eprintln!("skipped: one core");
        return;
    }
    let d = tmp("real-jobs");
    let args = [
        "eval",
        "--clock",
        "real",
        "--time-scale",
        "0.005",
        "--methods",
        "pace,react",
        "--tasks",
        "0",
        "--seeds",
        "42,84",
        "--jobs",
        "2",
        "--rt",
        "warn",
        "--out",
        d.to_str().unwrap(),
        "--quiet",
    ];
    assert_eq!(pace(&args), 0);
    let rows = lines(&d);
    assert_eq!(rows.len(), 4);
    let cores: std::collections::BTreeSet<u64> = rows
        .iter()
        .map(|r| r["metrics"]["exec_ran_on"].as_u64().expect("a pinned core"))
        .collect();
    // Worker 0 pins to core 0, worker 1 to core 1; each takes an episode from the queue
    // of four as it starts.
    assert_eq!(cores, [0, 1].into_iter().collect(), "{rows:?}");
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn every_suite_reports_what_it_cost() {
    let d = tmp("suite-time");
    let out = d.to_str().unwrap();
    let args = [
        "eval", "--suite", "all", "--tasks", "0", "--seeds", "42", "--out", out, "--quiet",
    ];
    assert_eq!(pace(&args), 0);
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d.join("summary.json")).unwrap()).unwrap();
    let times = summary["suite_time"].as_array().unwrap();
    let names: Vec<&str> = times.iter().map(|t| t["suite"].as_str().unwrap()).collect();
    assert_eq!(
        names,
        ["main", "control", "allocation", "sweep", "complexity"]
    );
    // One instance: a suite has one episode per method; PACE's is shared, not rerun.
    for t in times {
        assert_eq!(t["episodes"], t["methods"], "{t}");
        assert!(t["worker_s"].as_f64().unwrap() > 0.0, "{t}");
    }
    let sweep = times.iter().find(|t| t["suite"] == "sweep").unwrap();
    assert_eq!(sweep["methods"], 9);
    let stored = lines(&d).len();
    let counted: u64 = times.iter().map(|t| t["episodes"].as_u64().unwrap()).sum();
    assert!(
        counted > stored as u64,
        "shared episodes count in each suite"
    );
    let readme = std::fs::read_to_string(d.join("README.md")).unwrap();
    assert!(readme.contains("| sweep | 9 | 9 |"), "{readme}");
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn a_profile_file_runs_is_recorded_and_keeps_its_folder_to_itself() {
    let d = tmp("profile-file");
    std::fs::create_dir_all(&d).unwrap();
    let (a, b) = (d.join("more-invalid.toml"), d.join("fewer-invalid.toml"));
    std::fs::write(&a, "base = \"paper\"\ninvalid_share = 0.75\n").unwrap();
    std::fs::write(&b, "base = \"paper\"\ninvalid_share = 0.1\n").unwrap();
    let out = d.join("out");
    let run = |profile: &Path| {
        pace(&[
            "eval",
            "--methods",
            "pace",
            "--tasks",
            "0",
            "--seeds",
            "42",
            "--profile",
            profile.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--quiet",
        ])
    };
    assert_eq!(run(&a), 0);
    let stored = lines(&out);
    assert_eq!(stored.len(), 1);
    let model = &stored[0]["run"]["model"];
    assert_eq!(model["profile"], "more-invalid", "{}", stored[0]);
    assert_eq!(model["invalid_share"], 0.75, "{}", stored[0]);
    // Another profile file is another configuration: refused, nothing mixed in.
    assert_eq!(run(&b), 1);
    assert_eq!(lines(&out).len(), 1);
    // A bad file is refused before anything runs.
    let bad = d.join("bad.toml");
    std::fs::write(&bad, "invalid_shares = 0.5\n").unwrap();
    let fresh = d.join("fresh");
    let code = pace(&[
        "eval",
        "--profile",
        bad.to_str().unwrap(),
        "--out",
        fresh.to_str().unwrap(),
        "--quiet",
    ]);
    assert_eq!(code, 1);
    assert!(!fresh.exists());
    std::fs::remove_dir_all(&d).unwrap();
}
