//! Simulator benchmark (issue 2, part 8): step throughput, the optimal planner over the
//! benchmark instances, and the fast planner's next-action latency.
//!
//! ```text
//! sim_bench walk  [--walks 5] [--steps 200] [--rng-seed 1] [--actions-out FILE] [--category synchronous]
//! sim_bench replay --actions FILE [--repeats 20]      # time the Rust side on a recorded file
//! sim_bench astar [--category synchronous|asynchronous|all] [--time-limit 60] [--max-states N]
//! sim_bench fast  [--category all]
//! ```
//! Every subcommand prints the machine facts first and can write its results as JSON
//! (`--json-out FILE`). Percentiles are nearest-rank over the measured samples.

use std::fmt::Write as _;
use std::hint::black_box;
use std::path::PathBuf;
use std::process::Command;
use std::time::{Duration, Instant};

use clap::{Parser, Subcommand, ValueEnum};
use pace_sim::plan::{self, Limits};
use pace_sim::{Action, PlanError, Problem};
use serde_json::{Value, json};

#[derive(Parser, Debug)]
#[command(about = "pace-sim benchmarks: step throughput, optimal planner, fast planner")]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
    /// Also write the results (with the machine facts) to this JSON file.
    #[arg(long, global = true)]
    json_out: Option<PathBuf>,
}

#[derive(Subcommand, Debug)]
enum Cmd {
    /// Seeded random walks over the instances: steps/s and ns per step.
    Walk {
        #[arg(long, default_value_t = 5)]
        walks: usize,
        #[arg(long, default_value_t = 200)]
        steps: usize,
        #[arg(long, default_value_t = 1)]
        rng_seed: u64,
        #[arg(long, value_enum, default_value_t = Category::Synchronous)]
        category: Category,
        /// Write the exact action strings of every walk here (input of the Python peer).
        #[arg(long)]
        actions_out: Option<PathBuf>,
        /// Untimed passes over the recorded walks used to measure throughput.
        #[arg(long, default_value_t = 20)]
        repeats: usize,
    },
    /// Replays a walk file written by `walk` and times the Rust side only.
    Replay {
        #[arg(long)]
        actions: PathBuf,
        #[arg(long, default_value_t = 20)]
        repeats: usize,
    },
    /// A* (optimal) on every instance of the category.
    Astar {
        #[arg(long, value_enum, default_value_t = Category::Synchronous)]
        category: Category,
        /// Per-instance wall-clock limit in seconds.
        #[arg(long, default_value_t = 60.0)]
        time_limit: f64,
        #[arg(long, default_value_t = 8_000_000)]
        max_states: usize,
        /// Only tasks whose name contains this string.
        #[arg(long)]
        filter: Option<String>,
    },
    /// Follows one `plan::FastPlanner` from the initial state to the goal on every instance,
    /// then times cold queries (a fresh planner each) from random reachable states.
    Fast {
        #[arg(long, value_enum, default_value_t = Category::All)]
        category: Category,
        #[arg(long)]
        filter: Option<String>,
        /// Random reachable states per instance for the cold-query part (0 skips it).
        #[arg(long, default_value_t = 20)]
        cold_states: usize,
        #[arg(long, default_value_t = 1)]
        rng_seed: u64,
    },
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
enum Category {
    Synchronous,
    Asynchronous,
    All,
}

impl Category {
    fn instances(self, filter: Option<&str>) -> Vec<(String, u64)> {
        Problem::instance_names()
            .into_iter()
            .filter(|(task, _)| match self {
                Category::Synchronous => task.starts_with("synchronous/"),
                Category::Asynchronous => task.starts_with("asynchronous/"),
                Category::All => true,
            })
            .filter(|(task, _)| filter.is_none_or(|f| task.contains(f)))
            .collect()
    }
}

fn main() {
    let cli = Cli::parse();
    let facts = machine_facts();
    print_facts(&facts);
    let result = match cli.cmd {
        Cmd::Walk {
            walks,
            steps,
            rng_seed,
            category,
            actions_out,
            repeats,
        } => walk(walks, steps, rng_seed, category, actions_out, repeats),
        Cmd::Replay { actions, repeats } => replay(&actions, repeats),
        Cmd::Astar {
            category,
            time_limit,
            max_states,
            filter,
        } => astar(category, time_limit, max_states, filter.as_deref()),
        Cmd::Fast {
            category,
            filter,
            cold_states,
            rng_seed,
        } => fast(category, filter.as_deref(), cold_states, rng_seed),
    };
    let end_load = read_trim("/proc/loadavg");
    println!("load at end: {end_load}");
    if let Some(path) = cli.json_out {
        let doc = json!({"machine": facts, "load_at_end": end_load, "result": result});
        std::fs::write(&path, serde_json::to_string_pretty(&doc).unwrap() + "\n")
            .unwrap_or_else(|e| panic!("cannot write {}: {e}", path.display()));
        println!("results written to {}", path.display());
    }
}

// ---------------------------------------------------------------------------------------
// Machine facts and statistics

fn read_trim(path: &str) -> String {
    std::fs::read_to_string(path)
        .map(|s| s.trim().to_owned())
        .unwrap_or_else(|_| "unknown".into())
}

fn machine_facts() -> Value {
    let cpuinfo = std::fs::read_to_string("/proc/cpuinfo").unwrap_or_default();
    let model = cpuinfo
        .lines()
        .find_map(|l| l.strip_prefix("model name")?.split_once(':'))
        .map(|(_, m)| m.trim().to_owned())
        .unwrap_or_else(|| "unknown".into());
    let processors = cpuinfo
        .lines()
        .filter(|l| l.starts_with("processor"))
        .count();
    let date = Command::new("date")
        .args(["-u", "+%Y-%m-%dT%H:%M:%SZ"])
        .output()
        .ok()
        .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_owned())
        .unwrap_or_default();
    json!({
        "date_utc": date,
        "kernel": read_trim("/proc/sys/kernel/osrelease"),
        "cpu_model": model,
        "cpu_processors": processors,
        "available_parallelism": std::thread::available_parallelism().map(|n| n.get()).unwrap_or(0),
        "load_at_start": read_trim("/proc/loadavg"),
        "profile": if cfg!(debug_assertions) { "debug" } else { "release" },
    })
}

fn print_facts(f: &Value) {
    println!(
        "machine: kernel {} | {} x {} (available parallelism {}) | {} build | {}",
        f["kernel"].as_str().unwrap_or(""),
        f["cpu_processors"],
        f["cpu_model"].as_str().unwrap_or(""),
        f["available_parallelism"],
        f["profile"].as_str().unwrap_or(""),
        f["date_utc"].as_str().unwrap_or(""),
    );
    println!(
        "load at start: {}",
        f["load_at_start"].as_str().unwrap_or("")
    );
}

/// Nearest-rank percentile of sorted samples.
fn pct(sorted: &[u64], p: f64) -> u64 {
    if sorted.is_empty() {
        return 0;
    }
    let rank = ((p / 100.0) * sorted.len() as f64).ceil() as usize;
    sorted[rank.clamp(1, sorted.len()) - 1]
}

fn summary_ns(samples: &mut [u64]) -> Value {
    samples.sort_unstable();
    let n = samples.len();
    let mean = if n == 0 {
        0.0
    } else {
        samples.iter().map(|&x| x as f64).sum::<f64>() / n as f64
    };
    json!({
        "n": n,
        "mean_ns": mean,
        "p50_ns": pct(samples, 50.0),
        "p99_ns": pct(samples, 99.0),
        "max_ns": samples.last().copied().unwrap_or(0),
    })
}

fn fmt_ns(ns: u64) -> String {
    if ns >= 1_000_000 {
        format!("{:.2} ms", ns as f64 / 1e6)
    } else if ns >= 10_000 {
        format!("{:.1} us", ns as f64 / 1e3)
    } else {
        format!("{ns} ns")
    }
}

/// CPU time this thread has used, ns: a query's own work, without the time the scheduler
/// gave the core to another process (on a loaded 2-core machine a preemption lasts
/// milliseconds, longer than the query).
fn thread_cpu_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec; the clock id is a constant Linux knows.
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    if rc != 0 {
        return 0;
    }
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// SplitMix64: a tiny seeded generator, so walks are reproducible without a dependency.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    fn below(&mut self, n: usize) -> usize {
        (self.next() % n as u64) as usize
    }
}

// ---------------------------------------------------------------------------------------
// (a) Step throughput

struct Walk {
    task: String,
    seed: u64,
    index: usize,
    rng_seed: u64,
    actions: Vec<Action>,
    texts: Vec<String>,
    ended: &'static str,
    final_observation: String,
}

fn walk(
    walks: usize,
    steps: usize,
    rng_seed: u64,
    category: Category,
    actions_out: Option<PathBuf>,
    repeats: usize,
) -> Value {
    let instances = category.instances(None);
    println!(
        "\n== step throughput: {walks} seeded random walk(s) of up to {steps} steps on {} instances ==",
        instances.len()
    );
    let mut step_ns = Vec::new();
    let mut enum_ns = Vec::new();
    let mut recorded = Vec::new();
    let mut problems = Vec::new();
    for (task, seed) in &instances {
        let problem = Problem::load_instance(task, Some(*seed)).expect("instance loads");
        for w in 0..walks {
            // One independent stream per (instance, walk), derived from the run's seed.
            let ws =
                rng_seed ^ (seed.wrapping_mul(0x1000_0000_01B3)) ^ ((w as u64) << 40) ^ fnv(task);
            let mut rng = Rng(ws);
            let mut state = problem.initial_state();
            let mut valid = Vec::new();
            let mut rec = Walk {
                task: task.clone(),
                seed: *seed,
                index: w,
                rng_seed: ws,
                actions: Vec::new(),
                texts: Vec::new(),
                ended: "steps",
                final_observation: String::new(),
            };
            for _ in 0..steps {
                valid.clear();
                let t0 = Instant::now();
                problem.for_each_valid_action(&state, |a| valid.push(a));
                enum_ns.push(t0.elapsed().as_nanos() as u64);
                let a = valid[rng.below(valid.len())];
                let t1 = Instant::now();
                let out = problem.step(&mut state, &a);
                step_ns.push(t1.elapsed().as_nanos() as u64);
                match out {
                    Ok(o) => {
                        rec.actions.push(a);
                        rec.texts.push(problem.action_text(&a));
                        if o.done {
                            rec.ended = "goal";
                            break;
                        }
                    }
                    Err(e) => {
                        // Counted in the sample but not recorded: the peer stops here too.
                        step_ns.pop();
                        rec.ended = "step_error";
                        eprintln!("{task}_{seed} walk {w}: step error: {e}");
                        break;
                    }
                }
            }
            rec.final_observation = problem.observation_text(&state);
            recorded.push(rec);
        }
        problems.push(problem);
    }
    let total_steps: usize = recorded.iter().map(|w| w.actions.len()).sum();
    let goals = recorded.iter().filter(|w| w.ended == "goal").count();
    let errors = recorded.iter().filter(|w| w.ended == "step_error").count();
    let step_summary = summary_ns(&mut step_ns);
    let enum_summary = summary_ns(&mut enum_ns);
    println!(
        "walks: {} | total steps: {total_steps} | walks ended at the goal: {goals} | step errors: {errors}",
        recorded.len()
    );
    print_ns_line("step() per call (individually timed)", &step_summary);
    print_ns_line(
        "valid-action enumeration per state (individually timed)",
        &enum_summary,
    );
    let throughput = throughput(&problems, &recorded, walks, repeats);
    if let Some(path) = &actions_out {
        write_walks(path, &recorded, steps, rng_seed);
        println!("action sequences written to {}", path.display());
    }
    json!({
        "kind": "walk",
        "category": format!("{category:?}").to_lowercase(),
        "instances": instances.len(),
        "walks_per_instance": walks,
        "max_steps_per_walk": steps,
        "rng_seed": rng_seed,
        "total_steps": total_steps,
        "walks_ended_at_goal": goals,
        "walks_ended_by_step_error": errors,
        "step_timed": step_summary,
        "valid_actions_timed": enum_summary,
        "throughput": throughput,
    })
}

fn fnv(s: &str) -> u64 {
    s.bytes().fold(0xcbf2_9ce4_8422_2325u64, |h, b| {
        (h ^ b as u64).wrapping_mul(0x0100_0000_01b3)
    })
}

fn print_ns_line(label: &str, s: &Value) {
    println!(
        "{label}: n {} | mean {:.0} ns | p50 {} | p99 {} | max {}",
        s["n"],
        s["mean_ns"].as_f64().unwrap_or(0.0),
        fmt_ns(s["p50_ns"].as_u64().unwrap_or(0)),
        fmt_ns(s["p99_ns"].as_u64().unwrap_or(0)),
        fmt_ns(s["max_ns"].as_u64().unwrap_or(0)),
    );
}

/// Whole-pass timing over the recorded walks (no per-step clock reads): steps/s for
/// `step` alone and for `step` + valid-action enumeration (what an agent loop needs).
fn throughput(problems: &[Problem], walks: &[Walk], per_instance: usize, repeats: usize) -> Value {
    let total: usize = walks.iter().map(|w| w.actions.len()).sum();
    let mut best_step = f64::INFINITY;
    let mut best_loop = f64::INFINITY;
    let mut best_obs = f64::INFINITY;
    let mut valid = Vec::with_capacity(64);
    for _ in 0..repeats.max(1) {
        let t0 = Instant::now();
        for (i, w) in walks.iter().enumerate() {
            let problem = &problems[i / per_instance.max(1)];
            let mut state = problem.initial_state();
            for a in &w.actions {
                black_box(problem.step(&mut state, a).unwrap());
            }
            black_box(&state);
        }
        best_step = best_step.min(t0.elapsed().as_secs_f64());
        let t1 = Instant::now();
        for (i, w) in walks.iter().enumerate() {
            let problem = &problems[i / per_instance.max(1)];
            let mut state = problem.initial_state();
            for a in &w.actions {
                valid.clear();
                problem.for_each_valid_action(&state, |x| valid.push(x));
                black_box(&valid);
                black_box(problem.step(&mut state, a).unwrap());
            }
        }
        best_loop = best_loop.min(t1.elapsed().as_secs_f64());
        let t2 = Instant::now();
        for (i, w) in walks.iter().enumerate() {
            let problem = &problems[i / per_instance.max(1)];
            let mut state = problem.initial_state();
            for a in &w.actions {
                black_box(problem.step(&mut state, a).unwrap());
                black_box(problem.observation_text(&state));
            }
        }
        best_obs = best_obs.min(t2.elapsed().as_secs_f64());
    }
    let step_ns = best_step * 1e9 / total.max(1) as f64;
    let loop_ns = best_loop * 1e9 / total.max(1) as f64;
    let obs_ns = best_obs * 1e9 / total.max(1) as f64;
    println!(
        "throughput (best of {} passes over the {total} recorded steps, initial-state clone included):",
        repeats.max(1)
    );
    println!(
        "  step only: {:.0} steps/s = {step_ns:.0} ns/step",
        1e9 / step_ns
    );
    println!(
        "  valid actions + step: {:.0} steps/s = {loop_ns:.0} ns/step",
        1e9 / loop_ns
    );
    println!(
        "  step + observation text (what Robotouille's env.step returns): {:.0} steps/s = {obs_ns:.0} ns/step",
        1e9 / obs_ns
    );
    json!({
        "passes": repeats.max(1),
        "steps_per_pass": total,
        "step_only_ns_per_step": step_ns,
        "step_only_steps_per_s": 1e9 / step_ns,
        "valid_actions_plus_step_ns_per_step": loop_ns,
        "valid_actions_plus_step_steps_per_s": 1e9 / loop_ns,
        "step_plus_observation_ns_per_step": obs_ns,
        "step_plus_observation_steps_per_s": 1e9 / obs_ns,
    })
}

fn write_walks(path: &PathBuf, walks: &[Walk], steps: usize, rng_seed: u64) {
    let list: Vec<Value> = walks
        .iter()
        .map(|w| {
            let (cat, name) = w.task.split_once('/').unwrap();
            json!({
                "task": w.task,
                "seed": w.seed,
                "instance_file": format!("instances/{cat}/{name}_{}.json", w.seed),
                "walk": w.index,
                "rng_seed": w.rng_seed,
                "ended": w.ended,
                "actions": w.texts,
                "final_observation": w.final_observation,
            })
        })
        .collect();
    let doc = json!({
        "format": "pace sim_bench walks v1",
        "generator": "sim_bench walk (SplitMix64 uniform choice among the valid actions)",
        "max_steps_per_walk": steps,
        "rng_seed": rng_seed,
        "walks": list,
    });
    std::fs::write(path, serde_json::to_string(&doc).unwrap() + "\n")
        .unwrap_or_else(|e| panic!("cannot write {}: {e}", path.display()));
}

fn replay(path: &PathBuf, repeats: usize) -> Value {
    let text = std::fs::read_to_string(path)
        .unwrap_or_else(|e| panic!("cannot read {}: {e}", path.display()));
    let doc: Value = serde_json::from_str(&text).expect("walk file is JSON");
    let mut problems = Vec::new();
    let mut walks = Vec::new();
    for w in doc["walks"].as_array().expect("walks array") {
        let task = w["task"].as_str().unwrap();
        let seed = w["seed"].as_u64().unwrap();
        let problem = Problem::load_instance(task, Some(seed)).expect("instance loads");
        let mut state = problem.initial_state();
        let mut actions = Vec::new();
        for t in w["actions"].as_array().unwrap() {
            let a = problem
                .parse_action(&state, t.as_str().unwrap())
                .unwrap_or_else(|e| panic!("{task}_{seed}: {e}"));
            problem.step(&mut state, &a).unwrap();
            actions.push(a);
        }
        if let Some(want) = w["final_observation"].as_str() {
            assert_eq!(
                problem.observation_text(&state),
                want,
                "{task}_{seed}: final observation differs from the walk file"
            );
        }
        walks.push(Walk {
            task: task.to_owned(),
            seed,
            index: 0,
            rng_seed: 0,
            actions,
            texts: Vec::new(),
            ended: "",
            final_observation: String::new(),
        });
        problems.push(problem);
    }
    println!(
        "\n== replay of {} walk(s) from {} (Rust side) ==",
        walks.len(),
        path.display()
    );
    let mut step_ns = Vec::new();
    for (w, problem) in walks.iter().zip(&problems) {
        let mut state = problem.initial_state();
        for a in &w.actions {
            let t = Instant::now();
            black_box(problem.step(&mut state, a).unwrap());
            step_ns.push(t.elapsed().as_nanos() as u64);
        }
    }
    let timed = summary_ns(&mut step_ns);
    print_ns_line("step() per call (individually timed)", &timed);
    let tp = throughput(&problems, &walks, 1, repeats);
    json!({"kind": "replay", "file": path.display().to_string(), "step_timed": timed, "throughput": tp})
}

// ---------------------------------------------------------------------------------------
// (b) Optimal planner

fn astar(category: Category, time_limit: f64, max_states: usize, filter: Option<&str>) -> Value {
    let instances = category.instances(filter);
    let limits = Limits {
        max_states,
        time: Some(Duration::from_secs_f64(time_limit)),
        ..Limits::default()
    };
    println!(
        "\n== A* (optimal) on {} instances: per-instance limits {time_limit} s, {max_states} states ==",
        instances.len()
    );
    println!(
        "{:<58} {:>6} {:>6} {:>10} {:>10} {:>9}",
        "instance", "length", "limit", "expanded", "stored", "seconds"
    );
    let mut rows = Vec::new();
    let (mut solved, mut total_s, mut solved_s) = (0usize, 0.0f64, 0.0f64);
    for (task, seed) in &instances {
        let problem = Problem::load_instance(task, Some(*seed)).expect("instance loads");
        let t0 = Instant::now();
        let res = plan::astar(&problem, &problem.initial_state(), &limits);
        let secs = t0.elapsed().as_secs_f64();
        total_s += secs;
        let name = format!("{task}_{seed}");
        let limit = problem.step_limit();
        let row = match res {
            Ok(p) => {
                solved += 1;
                solved_s += secs;
                // Sanity: the plan reaches the goal.
                let mut s = problem.initial_state();
                let mut done = false;
                for a in &p.actions {
                    done = problem.step(&mut s, a).expect("plan step valid").done;
                }
                assert!(
                    done || p.actions.is_empty(),
                    "{name}: plan does not reach goal"
                );
                println!(
                    "{name:<58} {:>6} {:>6} {:>10} {:>10} {secs:>9.3}{}",
                    p.actions.len(),
                    limit.map(|l| l.to_string()).unwrap_or_default(),
                    p.expanded,
                    p.stored,
                    if p.optimal {
                        ""
                    } else {
                        "  (not proven optimal)"
                    }
                );
                json!({"instance": name, "length": p.actions.len(), "optimal": p.optimal,
                       "expanded": p.expanded, "stored": p.stored, "seconds": secs,
                       "step_limit": limit})
            }
            Err(e) => {
                let (kind, expanded) = match &e {
                    PlanError::TimeLimit { expanded, .. } => ("time_limit", Some(*expanded)),
                    PlanError::StateLimit { expanded, .. } => ("state_limit", Some(*expanded)),
                    PlanError::NoPlan { expanded } => ("no_plan", Some(*expanded)),
                    PlanError::DepthLimit { .. } => ("depth_limit", None),
                    PlanError::Step(_) => ("step_error", None),
                };
                println!(
                    "{name:<58} {:>6} {:>6} {:>10} {:>10} {secs:>9.3}  LIMIT: {e}",
                    "-",
                    limit.map(|l| l.to_string()).unwrap_or_default(),
                    expanded.map(|x| x.to_string()).unwrap_or_default(),
                    ""
                );
                json!({"instance": name, "error": kind, "message": e.to_string(),
                       "expanded": expanded, "seconds": secs, "step_limit": limit})
            }
        };
        rows.push(row);
    }
    println!(
        "A* total: {} instances, {solved} solved optimally, {} hit a limit | wall time {total_s:.3} s total ({solved_s:.3} s on the solved ones)",
        instances.len(),
        instances.len() - solved
    );
    json!({
        "kind": "astar",
        "category": format!("{category:?}").to_lowercase(),
        "time_limit_s": time_limit,
        "max_states": max_states,
        "instances": instances.len(),
        "solved": solved,
        "limits_hit": instances.len() - solved,
        "total_seconds": total_s,
        "solved_seconds": solved_s,
        "rows": rows,
    })
}

// ---------------------------------------------------------------------------------------
// (c) Fast planner

/// The A* results this compares plan lengths with: the files `sim_bench astar
/// --json-out` wrote into `bench/results/` (see bench/ASTAR.md).
const OPTIMA_FILES: [&str; 2] = [
    concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/results/astar_synchronous.json"
    ),
    concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/results/astar_asynchronous.json"
    ),
];

/// Optimal lengths by instance name (`task_seed`), from [`OPTIMA_FILES`]; instances where
/// A* hit its limit are absent. A missing or unreadable file is reported and skipped (the
/// ratios to optimal then cover fewer instances).
fn optimal_lengths() -> std::collections::HashMap<String, u32> {
    let mut out = std::collections::HashMap::new();
    for path in OPTIMA_FILES {
        let doc: Value = match std::fs::read_to_string(path)
            .map_err(|e| e.to_string())
            .and_then(|t| serde_json::from_str(&t).map_err(|e| e.to_string()))
        {
            Ok(doc) => doc,
            Err(e) => {
                eprintln!("warning: no optimal lengths from {path}: {e}");
                continue;
            }
        };
        for row in doc["result"]["rows"].as_array().into_iter().flatten() {
            if row["optimal"] == json!(true)
                && let (Some(name), Some(len)) = (row["instance"].as_str(), row["length"].as_u64())
            {
                out.insert(name.to_owned(), len as u32);
            }
        }
    }
    out
}

fn fast(category: Category, filter: Option<&str>, cold_states: usize, rng_seed: u64) -> Value {
    let instances = category.instances(filter);
    println!(
        "\n== fast planner: one FastPlanner per instance (as the oracle keeps it), next_action from the initial state to the goal on {} instances ==",
        instances.len()
    );
    println!(
        "budget per query: {} expansions, {} heuristic evaluations; the first sample includes FastPlanner::new",
        plan::FAST_EXPANSIONS_PER_QUERY,
        plan::FAST_EVALUATIONS_PER_QUERY
    );
    println!(
        "{:<58} {:>5} {:>5} {:>4} {:>5} {:>10} {:>10} {:>10} {:>10}",
        "instance", "steps", "limit", "opt", "goal", "first", "p50", "p99", "max"
    );
    let optima = optimal_lengths();
    let mut all = Vec::new();
    let mut firsts = Vec::new();
    let mut rows = Vec::new();
    let mut worst_p99 = (0u64, String::new());
    let mut all_cpu = Vec::new();
    let mut worst_p99_cpu = (0u64, String::new());
    let (mut reached, mut within_limit, mut p99_ok) = (0usize, 0usize, 0usize);
    let mut ratios = Vec::new();
    let mut per_cat: std::collections::BTreeMap<&str, [usize; 4]> = Default::default();
    let (mut max_expanded, mut max_evaluated) = (0u32, 0u32);
    // Where the answers came from: [recipe plan, lookahead, remembered plan].
    let mut sources = [0usize; 3];
    for (task, seed) in &instances {
        let problem = Problem::load_instance(task, Some(*seed)).expect("instance loads");
        let limit = problem.step_limit();
        // Follow the planner past the step limit (up to a generous cap) so a miss shows
        // how far off it is.
        let cap = limit.unwrap_or(200).saturating_mul(3).max(50) as usize;
        let mut state = problem.initial_state();
        let mut samples = Vec::new();
        let mut cpu_samples = Vec::new();
        let mut steps = 0usize;
        let mut outcome = "goal";
        let mut note = String::new();
        let c0 = thread_cpu_ns();
        let t0 = Instant::now();
        let mut planner = plan::FastPlanner::new(&problem);
        let mut construct_ns = Some(t0.elapsed().as_nanos() as u64);
        let mut construct_cpu_ns = Some(thread_cpu_ns() - c0);
        loop {
            let c0 = thread_cpu_ns();
            let t0 = Instant::now();
            let r = planner.next_action(&state);
            let ns = t0.elapsed().as_nanos() as u64 + construct_ns.take().unwrap_or(0);
            let cpu = thread_cpu_ns() - c0 + construct_cpu_ns.take().unwrap_or(0);
            samples.push(ns);
            cpu_samples.push(cpu);
            let q = planner.last_query();
            max_expanded = max_expanded.max(q.expanded);
            max_evaluated = max_evaluated.max(q.evaluated);
            if matches!(r, Ok(Some(_))) {
                sources[if q.recipe {
                    0
                } else if q.remembered {
                    2
                } else {
                    1
                }] += 1;
            }
            match r {
                Ok(None) => break,
                Ok(Some(a)) => {
                    problem.step(&mut state, &a).expect("next_action is valid");
                    steps += 1;
                    if steps >= cap && !problem.is_goal(&state) {
                        outcome = "cap";
                        break;
                    }
                }
                Err(e) => {
                    outcome = "error";
                    let _ = write!(note, "{e}");
                    break;
                }
            }
        }
        let goal = outcome == "goal";
        reached += goal as usize;
        let ok_limit = goal && limit.is_none_or(|l| steps as u32 <= l);
        within_limit += ok_limit as usize;
        let optimal = optima.get(&format!("{task}_{seed}")).copied();
        if goal && let Some(o) = optimal {
            ratios.push(steps as f64 / f64::from(o));
        }
        let first = samples[0];
        firsts.push(first);
        all.extend_from_slice(&samples);
        all_cpu.extend_from_slice(&cpu_samples);
        let s = summary_ns(&mut samples);
        let s_cpu = summary_ns(&mut cpu_samples);
        let p99 = s["p99_ns"].as_u64().unwrap_or(0);
        let p99_cpu = s_cpu["p99_ns"].as_u64().unwrap_or(0);
        if p99_cpu > worst_p99_cpu.0 {
            worst_p99_cpu = (p99_cpu, format!("{task}_{seed}"));
        }
        p99_ok += (p99 < 5_000_000) as usize;
        let c = per_cat
            .entry(if task.starts_with("synchronous/") {
                "synchronous"
            } else {
                "asynchronous"
            })
            .or_default();
        c[0] += goal as usize;
        c[1] += ok_limit as usize;
        c[2] += (p99 < 5_000_000) as usize;
        c[3] += 1;
        let name = format!("{task}_{seed}");
        if p99 > worst_p99.0 {
            worst_p99 = (p99, name.clone());
        }
        println!(
            "{name:<58} {steps:>5} {:>5} {:>4} {:>5} {:>10} {:>10} {:>10} {:>10}{}",
            limit.map(|l| l.to_string()).unwrap_or_default(),
            optimal.map(|l| l.to_string()).unwrap_or_else(|| "?".into()),
            if goal { "yes" } else { "NO" },
            fmt_ns(first),
            fmt_ns(s["p50_ns"].as_u64().unwrap_or(0)),
            fmt_ns(p99),
            fmt_ns(s["max_ns"].as_u64().unwrap_or(0)),
            if note.is_empty() {
                String::new()
            } else {
                format!("  {note}")
            },
        );
        rows.push(
            json!({"instance": name, "steps": steps, "step_limit": limit,
                   "optimal_length": optimal, "outcome": outcome,
                   "within_step_limit": ok_limit, "first_call_ns": first,
                   "error": if note.is_empty() { Value::Null } else { json!(note) },
                   "calls": s, "calls_cpu": s_cpu}),
        );
    }
    let overall = summary_ns(&mut all);
    let overall_cpu = summary_ns(&mut all_cpu);
    let first_calls = summary_ns(&mut firsts);
    println!(
        "fast planner: {reached}/{} reached the goal, {within_limit} within the step limit, {p99_ok} with next-action p99 < 5 ms",
        instances.len()
    );
    for (cat, c) in &per_cat {
        println!(
            "  {cat}: {}/{} reached, {} within the step limit, {} with p99 < 5 ms",
            c[0], c[3], c[1], c[2]
        );
    }
    ratios.sort_by(|a, b| a.total_cmp(b));
    let mean_ratio = ratios.iter().sum::<f64>() / ratios.len().max(1) as f64;
    println!(
        "plan length / optimal over {} instances with a known optimum that reached the goal: mean {mean_ratio:.3}, median {:.3}, max {:.3}; {} optimal",
        ratios.len(),
        ratios.get(ratios.len() / 2).copied().unwrap_or(0.0),
        ratios.last().copied().unwrap_or(0.0),
        ratios.iter().filter(|&&r| r <= 1.0).count()
    );
    println!("largest query: {max_expanded} expansions, {max_evaluated} heuristic evaluations");
    println!(
        "answers: {} from a new recipe plan, {} from the lookahead, {} from a remembered plan",
        sources[0], sources[1], sources[2]
    );
    print_ns_line("next_action per call, all instances", &overall);
    print_ns_line("first call (incl. FastPlanner::new)", &first_calls);
    print_ns_line("next_action thread CPU time per call", &overall_cpu);
    println!(
        "worst per-instance p99: {} ({}) | target p99 < 5 ms on every instance: {}",
        fmt_ns(worst_p99.0),
        worst_p99.1,
        if worst_p99.0 < 5_000_000 {
            "MET"
        } else {
            "NOT MET"
        }
    );
    println!(
        "worst per-instance p99 of thread CPU time: {} ({}); where it is far below the wall-clock p99, the difference is preemption by other processes",
        fmt_ns(worst_p99_cpu.0),
        worst_p99_cpu.1,
    );
    let cold = if cold_states > 0 {
        cold_queries(&instances, cold_states, rng_seed)
    } else {
        Value::Null
    };
    json!({
        "kind": "fast",
        "answers_from_recipe": sources[0],
        "answers_from_lookahead": sources[1],
        "answers_remembered": sources[2],
        "cold": cold,
        "category": format!("{category:?}").to_lowercase(),
        "instances": instances.len(),
        "reached_goal": reached,
        "within_step_limit": within_limit,
        "overall_calls": overall,
        "overall_calls_cpu": overall_cpu,
        "worst_instance_p99_ns": worst_p99.0,
        "worst_instance": worst_p99.1,
        "worst_instance_p99_cpu_ns": worst_p99_cpu.0,
        "worst_instance_cpu": worst_p99_cpu.1,
        "instances_p99_under_5ms": p99_ok,
        "first_calls": first_calls,
        "length_ratio_mean": mean_ratio,
        "length_ratio_max": ratios.last().copied(),
        "max_expanded_per_query": max_expanded,
        "max_evaluated_per_query": max_evaluated,
        "expansions_per_query": plan::FAST_EXPANSIONS_PER_QUERY,
        "evaluations_per_query": plan::FAST_EVALUATIONS_PER_QUERY,
        "rows": rows,
    })
}

/// Cold queries: from `per_instance` random reachable states of every instance (a seeded
/// random walk of random length up to the step limit), a fresh `FastPlanner` answers once;
/// the time includes its construction. This is what a query costs the first time the
/// world is somewhere no plan covers.
fn cold_queries(instances: &[(String, u64)], per_instance: usize, rng_seed: u64) -> Value {
    println!(
        "\n== fast planner, cold queries: a fresh FastPlanner per query (construction included), {per_instance} random reachable states per instance, rng seed {rng_seed} =="
    );
    let mut all = Vec::new();
    let mut cpu_all = Vec::new();
    let mut worst = (0u64, String::new());
    let (mut from_recipe, mut over_5ms_instances, mut errors) = (0usize, 0usize, 0usize);
    let mut actions = Vec::new();
    for (i, (task, seed)) in instances.iter().enumerate() {
        let problem = Problem::load_instance(task, Some(*seed)).expect("instance loads");
        let limit = problem.step_limit().unwrap_or(60) as usize;
        let mut rng = Rng(rng_seed ^ (i as u64).wrapping_mul(0x2545_F491_4F6C_DD1D));
        let mut samples = Vec::with_capacity(per_instance);
        for _ in 0..per_instance {
            let mut state = problem.initial_state();
            let len = rng.below(limit + 1);
            for _ in 0..len {
                if problem.is_goal(&state) {
                    break;
                }
                actions.clear();
                problem.for_each_valid_action(&state, |a| actions.push(a));
                if actions.is_empty() {
                    break;
                }
                let a = actions[rng.below(actions.len())];
                problem.step(&mut state, &a).expect("valid action");
            }
            let c0 = thread_cpu_ns();
            let t0 = Instant::now();
            let mut planner = plan::FastPlanner::new(&problem);
            let r = planner.next_action(&state);
            samples.push(t0.elapsed().as_nanos() as u64);
            cpu_all.push(thread_cpu_ns() - c0);
            from_recipe += planner.last_query().recipe as usize;
            errors += r.is_err() as usize;
        }
        all.extend_from_slice(&samples);
        let s = summary_ns(&mut samples);
        let p99 = s["p99_ns"].as_u64().unwrap_or(0);
        over_5ms_instances += (p99 >= 5_000_000) as usize;
        if p99 > worst.0 {
            worst = (p99, format!("{task}_{seed}"));
        }
    }
    let overall = summary_ns(&mut all);
    let overall_cpu = summary_ns(&mut cpu_all);
    print_ns_line("cold next_action, all states", &overall);
    print_ns_line("cold next_action, thread CPU time", &overall_cpu);
    println!(
        "{} of {} cold queries answered with a whole recipe plan, {errors} errors; worst per-instance p99 {} ({}); instances with p99 >= 5 ms: {over_5ms_instances}",
        from_recipe,
        all.len(),
        fmt_ns(worst.0),
        worst.1
    );
    json!({
        "states_per_instance": per_instance,
        "rng_seed": rng_seed,
        "calls": overall,
        "calls_cpu": overall_cpu,
        "from_recipe": from_recipe,
        "errors": errors,
        "worst_instance_p99_ns": worst.0,
        "worst_instance": worst.1,
        "instances_p99_over_5ms": over_5ms_instances,
    })
}
