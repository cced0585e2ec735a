//! The executive's pipeline figures over many episodes of `pace run` (issue 5):
//!
//! 1. **hand-over latency**: actuator completion -> next command dispatched, for the steps
//!    whose proposal was ready at that completion (`StepRecord::handover_us` > 0), pooled
//!    over every hand-over of every episode. Target p99 <= 100 us.
//! 2. **watchdog cut latency**: deadline -> `cut()` called (the trace's `cut` records with
//!    `why: deadline`, `lateness_us`) and deadline -> stream closed (that lateness plus the
//!    bridge's `cut_latency_us` of the same job's proposal record: what the watchdog puts
//!    in `Summary::cut_total_us`), pooled per cut. Target p99 <= 1 ms.
//! 3. **measured vs analytic pipeline time**: `|pipeline_measured_s - pipeline_model_s| /
//!    pipeline_model_s` per episode, mean and max. Target <= 2 %.
//! 4. for context, the execution cycle's wake-up latency (`Summary::jitter_us`, per episode:
//!    only per-episode percentiles are published) and, with `--cyclictest`, cyclictest run
//!    afterwards in the same session for the summed episode duration, the way the execution
//!    thread runs (`--rt warn|strict`: `-m -p 80 -a 0`, SCHED_FIFO 80 on core 0 with
//!    mlockall; `--rt off`: `--policy=other`, unpinned), 1 kHz, `--laptop` (the executive
//!    does not hold `/dev/cpu_dma_latency`); the ratio of the p99s.
//!
//! Every episode is exactly `pace run --json --trace FILE` (`pace_executive::cli::run::
//! episode::run`: the in-process synthetic reasoning server and the simulated actuator), on
//! the instances of `--category` in rotation: task `i % tasks`, seed `i / tasks` of the
//! task's testing seeds.
//!
//! ```text
//! exec_pipeline [--episodes 20] [--time-scale 0.05] [--method pace] [--rt warn]
//!               [--cyclictest] [--json-out FILE] [--trace-dir DIR] [--category synchronous]
//! ```
//! Prints the machine facts, a line per episode, a table of the pooled figures and one JSON
//! line (also written to `--json-out`). See `bench/EXEC.md`.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use clap::Parser;
use pace_drivers::histogram::LatencyHistogram;
use pace_drivers::rt::MachineFacts;
use pace_drivers::time::Nanos;
use pace_executive::cli::run::RunArgs;
use pace_executive::episode;
use pace_executive::run::Summary;
use serde_json::{Value, json};

/// Targets of issue 5.
const HANDOVER_P99_TARGET_US: f64 = 100.0;
const CUT_P99_TARGET_US: f64 = 1000.0;
const PIPELINE_ERR_TARGET: f64 = 0.02;
/// The execution thread's fixed settings (`run_episode`: core 0, SCHED_FIFO 80, 1 kHz).
const EXEC_PRIO: u8 = 80;
const EXEC_CORE: usize = 0;
const EXEC_PERIOD_US: u64 = 1000;

#[derive(Debug, Parser)]
#[command(
    name = "exec_pipeline",
    about = "Hand-over, cut and pipeline-time figures of `pace run`"
)]
struct Args {
    /// Episodes.
    #[arg(long, default_value_t = 20)]
    episodes: usize,
    /// Wall seconds per nominal second.
    #[arg(long, default_value_t = 0.05)]
    time_scale: f64,
    /// Method preset.
    #[arg(long, default_value = "pace")]
    method: String,
    /// Real-time policy of the execution thread: off, warn or strict.
    #[arg(long, default_value = "warn")]
    rt: String,
    /// Task category whose instances rotate.
    #[arg(long, default_value = "synchronous")]
    category: String,
    /// Run cyclictest afterwards for the same duration, the way the execution thread runs.
    #[arg(long)]
    cyclictest: bool,
    /// Write the result JSON here too.
    #[arg(long)]
    json_out: Option<PathBuf>,
    /// Keep the per-episode JSONL traces in this directory (default: a temporary one,
    /// removed at the end).
    #[arg(long)]
    trace_dir: Option<PathBuf>,
}

/// `pace run`'s own argument parser, so every episode gets `pace run`'s defaults.
#[derive(Debug, Parser)]
struct PaceRun {
    #[command(flatten)]
    run: RunArgs,
}

/// Per-cut values of one episode's trace.
#[derive(Debug, Default)]
struct TraceCuts {
    /// Deadline -> `cut()` called, us, per deadline cut.
    lateness_us: Vec<f64>,
    /// Deadline -> stream closed, us, per deadline cut whose proposal record was found.
    total_us: Vec<f64>,
    /// Deadline cuts without a proposal record of the same job.
    unpaired: usize,
}

fn read_trace(path: &Path) -> Result<TraceCuts, String> {
    let text =
        std::fs::read_to_string(path).map_err(|e| format!("read {}: {e}", path.display()))?;
    let mut cuts: Vec<(u64, f64)> = Vec::new();
    let mut cut_latency: HashMap<u64, f64> = HashMap::new();
    for (n, line) in text.lines().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        let v: Value = serde_json::from_str(line)
            .map_err(|e| format!("{} line {}: {e}", path.display(), n + 1))?;
        let kind = v["kind"].as_str().unwrap_or("");
        let job = v["job"].as_u64().unwrap_or(0);
        match kind {
            "cut" if v["why"] == "deadline" => {
                cuts.push((job, v["lateness_us"].as_f64().unwrap_or(0.0)));
            }
            "proposal" | "rejected" | "server_error" => {
                cut_latency
                    .entry(job)
                    .or_insert(v["cut_latency_us"].as_f64().unwrap_or(0.0));
            }
            _ => {}
        }
    }
    let mut out = TraceCuts::default();
    for (job, late) in cuts {
        out.lateness_us.push(late);
        match cut_latency.get(&job) {
            Some(c) => out.total_us.push(late + c),
            None => out.unpaired += 1,
        }
    }
    Ok(out)
}

/// Pooled percentiles with the convention of `Summary` (pace-drivers' histogram: 1 us
/// buckets below 1 ms, a percentile is its bucket's upper edge, clamped to the maximum).
fn pooled(values_us: &[f64], target_us: f64) -> Value {
    let mut h = LatencyHistogram::new();
    for &v in values_us {
        h.record(Nanos((v * 1e3).round().max(0.0) as u64));
    }
    let s = h.summary();
    json!({
        "count": s.count,
        "p50_us": s.p50.as_micros_f64(),
        "p90_us": s.p90.as_micros_f64(),
        "p99_us": s.p99.as_micros_f64(),
        "max_us": s.max.as_micros_f64(),
        "over_target": values_us.iter().filter(|&&v| v > target_us).count(),
    })
}

/// Time the hypervisor took from this VM's vCPUs (all cores), ms: `/proc/stat` steal
/// ticks (USER_HZ = 100).
fn steal_ms() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/stat").ok()?;
    let cpu = stat.lines().next()?;
    let ticks: u64 = cpu.split_whitespace().nth(8)?.parse().ok()?;
    Some(ticks as f64 * 10.0)
}

fn median(v: &mut [f64]) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        (v[n / 2 - 1] + v[n / 2]) / 2.0
    }
}

fn loadavg() -> String {
    std::fs::read_to_string("/proc/loadavg")
        .map(|s| s.split_whitespace().take(3).collect::<Vec<_>>().join(" "))
        .unwrap_or_else(|_| "unknown".into())
}

fn cpu_model() -> String {
    std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split_once(':'))
                .map(|(_, m)| m.trim().to_owned())
        })
        .unwrap_or_else(|| "unknown".into())
}

fn utc_now() -> String {
    std::process::Command::new("date")
        .args(["-u", "+%FT%TZ"])
        .output()
        .ok()
        .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_owned())
        .unwrap_or_default()
}

/// cyclictest for `secs` the way the execution thread runs under `rt`; percentiles of its
/// pooled histogram ([`pace_drivers::peer`]: the pace-drivers bucket convention, bucket k
/// = [k, k+1) us reported as k + 1, clamped to the maximum).
fn cyclictest(secs: u64, rt: &str) -> Result<Value, String> {
    let spec = pace_drivers::peer::CyclictestSpec {
        priority: (rt != "off").then_some(EXEC_PRIO),
        core: (rt != "off").then_some(EXEC_CORE),
        interval: std::time::Duration::from_micros(EXEC_PERIOD_US),
        duration: std::time::Duration::from_secs(secs),
    };
    println!("==> {}", spec.command_line());
    let run = pace_drivers::peer::run_cyclictest(&spec).map_err(|e| e.to_string())?;
    let h = &run.histogram;
    let us = |n: Nanos| n.0 / 1_000;
    Ok(json!({
        "cmd": run.command,
        "cycles": h.count(),
        "p50_us": us(h.percentile(0.5)),
        "p90_us": us(h.percentile(0.9)),
        "p99_us": us(h.percentile(0.99)),
        "max_us": us(h.max()),
        "overflow": run.overflows,
    }))
}

fn verdict(ok: bool) -> &'static str {
    if ok { "met" } else { "NOT met" }
}

fn main() {
    if let Err(e) = real_main() {
        eprintln!("exec_pipeline: {e}");
        std::process::exit(1);
    }
}

fn real_main() -> Result<(), String> {
    let a = Args::parse();
    if a.episodes == 0 {
        return Err("--episodes must be >= 1".into());
    }
    let tasks: Vec<_> = pace_sim::tasks()
        .into_iter()
        .filter(|t| t.category == a.category && !t.seeds.is_empty())
        .collect();
    if tasks.is_empty() {
        return Err(format!("no tasks in category {}", a.category));
    }
    let facts = MachineFacts::read();
    let cpu = cpu_model();
    let date = utc_now();
    println!("machine: {facts} | cpu {cpu}");
    let load_before = loadavg();
    println!("load before: {load_before}");

    let (trace_dir, keep_traces) = match &a.trace_dir {
        Some(d) => (d.clone(), true),
        None => (
            std::env::temp_dir().join(format!("pace-exec-pipeline-{}", std::process::id())),
            false,
        ),
    };
    std::fs::create_dir_all(&trace_dir)
        .map_err(|e| format!("create {}: {e}", trace_dir.display()))?;

    let mut handovers: Vec<f64> = Vec::new();
    let mut lateness: Vec<f64> = Vec::new();
    let mut totals: Vec<f64> = Vec::new();
    let mut errors: Vec<f64> = Vec::new();
    let mut jit_p50: Vec<f64> = Vec::new();
    let mut jit_p99: Vec<f64> = Vec::new();
    let mut jit_max = 0.0f64;
    let mut cycles = 0u64;
    let mut wall_total = 0.0f64;
    let mut rows: Vec<Value> = Vec::new();
    let mut failed_runs = 0usize;
    let mut steal_total = 0.0f64;
    let mut mismatches: Vec<String> = Vec::new();

    println!(
        "{:>3} {:<62} {:>5} {:>7} {:>8} {:>8} {:>7} {:>5} {:>8} {:>5} {:>8} {:>8} {:>8} {:>6}",
        "ep",
        "instance",
        "steps",
        "wall s",
        "meas s",
        "model s",
        "err %",
        "h/o",
        "h/o p99",
        "cuts",
        "cut p99",
        "jit p99",
        "jit max",
        "steal"
    );
    for i in 0..a.episodes {
        let t = &tasks[i % tasks.len()];
        let seed = t.seeds[(i / tasks.len()) % t.seeds.len()];
        let trace = trace_dir.join(format!("episode-{i:03}.jsonl"));
        let argv = [
            "pace-run".to_string(),
            "--task".into(),
            t.task.clone(),
            "--seed".into(),
            seed.to_string(),
            "--method".into(),
            a.method.clone(),
            "--time-scale".into(),
            a.time_scale.to_string(),
            "--rt".into(),
            a.rt.clone(),
            "--json".into(),
            "--trace".into(),
            trace.display().to_string(),
        ];
        let run = PaceRun::try_parse_from(&argv)
            .map_err(|e| e.to_string())?
            .run;
        let steal0 = steal_ms();
        let started = Instant::now();
        let res = episode::run(&run.episode);
        let wall_s = started.elapsed().as_secs_f64();
        let steal = steal_ms().zip(steal0).map(|(b, a)| b - a);
        steal_total += steal.unwrap_or(0.0);
        wall_total += wall_s;
        let s: Summary = match res {
            Ok(s) => s,
            Err(e) => {
                println!("{i:>3} {} seed {seed}: run failed: {e}", t.task);
                failed_runs += 1;
                rows.push(
                    json!({"episode": i, "task": t.task, "seed": seed, "error": e.to_string()}),
                );
                continue;
            }
        };
        let cuts = read_trace(&trace)?;
        let ep_h: Vec<f64> = s
            .records
            .iter()
            .map(|r| r.handover_us)
            .filter(|&h| h > 0.0)
            .collect();
        if ep_h.len() as u64 != s.handover_us.count {
            mismatches.push(format!(
                "episode {i}: {} hand-overs in the records, {} in Summary.handover_us",
                ep_h.len(),
                s.handover_us.count
            ));
        }
        if cuts.lateness_us.len() as u64 != s.deadline_cuts {
            mismatches.push(format!(
                "episode {i}: {} deadline cut records in the trace, Summary.deadline_cuts {}",
                cuts.lateness_us.len(),
                s.deadline_cuts
            ));
        }
        if cuts.total_us.len() as u64 != s.cut_total_us.count {
            mismatches.push(format!(
                "episode {i}: {} cuts paired with their proposal in the trace, Summary.cut_total_us.count {}",
                cuts.total_us.len(),
                s.cut_total_us.count
            ));
        }
        let err = if s.pipeline_model_s > 0.0 {
            (s.pipeline_measured_s - s.pipeline_model_s).abs() / s.pipeline_model_s
        } else {
            f64::NAN
        };
        let ep_h_p99 = pooled(&ep_h, HANDOVER_P99_TARGET_US)["p99_us"]
            .as_f64()
            .unwrap_or(0.0);
        let ep_cut_p99 = pooled(&cuts.total_us, CUT_P99_TARGET_US)["p99_us"]
            .as_f64()
            .unwrap_or(0.0);
        println!(
            "{i:>3} {:<62} {:>5} {:>7.2} {:>8.2} {:>8.2} {:>7.3} {:>5} {:>8.0} {:>5} {:>8.0} {:>8.0} {:>8.0} {:>6.0}{}",
            format!("{} seed {seed}", t.task),
            s.steps,
            wall_s,
            s.pipeline_measured_s,
            s.pipeline_model_s,
            100.0 * err,
            ep_h.len(),
            ep_h_p99,
            cuts.lateness_us.len(),
            ep_cut_p99,
            s.jitter_us.p99,
            s.jitter_us.max,
            steal.unwrap_or(f64::NAN),
            if s.success {
                String::new()
            } else {
                format!("  [{}]", s.end)
            }
        );
        rows.push(json!({
            "episode": i,
            "task": t.task,
            "seed": seed,
            "success": s.success,
            "end": s.end,
            "steps": s.steps,
            "wall_s": wall_s,
            "steal_ms": steal,
            "pipeline_measured_s": s.pipeline_measured_s,
            "pipeline_model_s": s.pipeline_model_s,
            "pipeline_error": err,
            "gap_s": s.gap_s,
            "gap_misses": s.gap_misses,
            "mispredictions": s.mispredictions,
            "invalid": s.invalid,
            "hiding_rate": s.hiding_rate,
            "handover_us": s.handover_us,
            "deadline_cuts": s.deadline_cuts,
            "superseded_cuts": s.superseded_cuts,
            "cut_lateness_us": s.cut_lateness_us,
            "cut_total_us": s.cut_total_us,
            "trace_unpaired_cuts": cuts.unpaired,
            "jitter_us": s.jitter_us,
            "cycle_overruns": s.cycle_overruns,
            "trace_lost": s.trace_lost,
        }));
        handovers.extend(ep_h);
        lateness.extend(cuts.lateness_us);
        totals.extend(cuts.total_us);
        if err.is_finite() {
            errors.push(err);
        }
        jit_p50.push(s.jitter_us.p50);
        jit_p99.push(s.jitter_us.p99);
        jit_max = jit_max.max(s.jitter_us.max);
        cycles += s.jitter_us.count;
    }
    let load_after = loadavg();
    println!("load after the episodes: {load_after}");
    if !keep_traces {
        let _ = std::fs::remove_dir_all(&trace_dir);
    }

    let h = pooled(&handovers, HANDOVER_P99_TARGET_US);
    let cl = pooled(&lateness, CUT_P99_TARGET_US);
    let ct = pooled(&totals, CUT_P99_TARGET_US);
    let err_mean = if errors.is_empty() {
        f64::NAN
    } else {
        errors.iter().sum::<f64>() / errors.len() as f64
    };
    let err_max = errors.iter().copied().fold(f64::NAN, f64::max);
    let jit = json!({
        "episodes": jit_p99.len(),
        "cycles": cycles,
        "p50_us_median_of_episodes": median(&mut jit_p50.clone()),
        "p99_us_median_of_episodes": median(&mut jit_p99.clone()),
        "p99_us_min_of_episodes": jit_p99.iter().copied().fold(f64::NAN, f64::min),
        "p99_us_max_of_episodes": jit_p99.iter().copied().fold(f64::NAN, f64::max),
        "max_us": jit_max,
    });

    let (ct_peer, load_after_peer) = if a.cyclictest {
        let secs = wall_total.ceil().max(1.0) as u64;
        let steal0 = steal_ms();
        let mut r = cyclictest(secs, &a.rt)?;
        r["steal_ms"] = json!(steal_ms().zip(steal0).map(|(b, a)| b - a));
        (Some(r), Some(loadavg()))
    } else {
        (None, None)
    };
    let ratio = ct_peer.as_ref().and_then(|c| {
        let p = c["p99_us"].as_f64()?;
        (p > 0.0).then(|| jit["p99_us_median_of_episodes"].as_f64().unwrap_or(0.0) / p)
    });

    let g = |v: &Value, k: &str| v[k].as_f64().unwrap_or(f64::NAN);
    let h_ok = g(&h, "p99_us") <= HANDOVER_P99_TARGET_US && g(&h, "count") > 0.0;
    let cl_ok = g(&cl, "p99_us") <= CUT_P99_TARGET_US && g(&cl, "count") > 0.0;
    let ct_ok = g(&ct, "p99_us") <= CUT_P99_TARGET_US && g(&ct, "count") > 0.0;
    let err_ok = err_max <= PIPELINE_ERR_TARGET;

    println!();
    println!(
        "exec_pipeline: {} episodes ({} failed to run), method {}, time scale {}, rt {}, {:.1} s of episodes, {:.0} ms stolen by the hypervisor",
        a.episodes, failed_runs, a.method, a.time_scale, a.rt, wall_total, steal_total
    );
    println!(
        "{:<44} {:>6} {:>9} {:>9} {:>9} {:>9} {:>6}  target",
        "figure", "n", "p50", "p90", "p99", "max", "over"
    );
    let line = |name: &str, v: &Value, target: &str, ok: bool| {
        println!(
            "{:<44} {:>6} {:>9.1} {:>9.1} {:>9.1} {:>9.1} {:>6}  {target}: {}",
            name,
            g(v, "count"),
            g(v, "p50_us"),
            g(v, "p90_us"),
            g(v, "p99_us"),
            g(v, "max_us"),
            g(v, "over_target"),
            verdict(ok)
        );
    };
    line(
        "hand-over: action end -> dispatch (us)",
        &h,
        "p99 <= 100 us",
        h_ok,
    );
    line(
        "cut: deadline -> cut() called (us)",
        &cl,
        "p99 <= 1 ms",
        cl_ok,
    );
    line(
        "cut: deadline -> stream closed (us)",
        &ct,
        "p99 <= 1 ms",
        ct_ok,
    );
    println!(
        "pipeline |measured - analytic| / analytic: mean {:.3} %, max {:.3} % over {} episodes  target <= 2 %: {}",
        100.0 * err_mean,
        100.0 * err_max,
        errors.len(),
        verdict(err_ok)
    );
    println!(
        "wake-up latency (per episode): p50 median {:.0} us, p99 median {:.0} us (min {:.0}, max {:.0}), max {:.0} us, {} cycles",
        g(&jit, "p50_us_median_of_episodes"),
        g(&jit, "p99_us_median_of_episodes"),
        g(&jit, "p99_us_min_of_episodes"),
        g(&jit, "p99_us_max_of_episodes"),
        jit_max,
        cycles
    );
    if let (Some(c), Some(r)) = (&ct_peer, ratio) {
        println!(
            "cyclictest (same session, {} cycles, {} ms stolen): p50 {} p90 {} p99 {} max {} us; p99 ratio pace (median of episodes) / cyclictest = {r:.2}",
            c["cycles"], c["steal_ms"], c["p50_us"], c["p90_us"], c["p99_us"], c["max_us"]
        );
    }
    for m in &mismatches {
        println!("note: {m}");
    }

    let out = json!({
        "bench": "exec_pipeline",
        "date": date,
        "machine": {
            "kernel": facts.kernel,
            "kernel_version": facts.kernel_version,
            "preemption": facts.preemption,
            "cores": facts.cores,
            "cpu": cpu,
        },
        "load": {
            "before": load_before,
            "after_episodes": load_after,
            "after_cyclictest": load_after_peer,
        },
        "config": {
            "episodes": a.episodes,
            "time_scale": a.time_scale,
            "method": a.method,
            "rt": a.rt,
            "category": a.category,
        },
        "failed_runs": failed_runs,
        "episodes_wall_s": wall_total,
        "episodes_steal_ms": steal_total,
        "handover_us": h,
        "cut_lateness_us": cl,
        "cut_total_us": ct,
        "pipeline_error": {"mean": err_mean, "max": err_max, "episodes": errors.len()},
        "jitter_us": jit,
        "cyclictest": ct_peer,
        "jitter_p99_ratio": ratio,
        "targets": {
            "handover_p99_le_100us": h_ok,
            "cut_lateness_p99_le_1ms": cl_ok,
            "cut_total_p99_le_1ms": ct_ok,
            "pipeline_error_max_le_2pct": err_ok,
        },
        "consistency_notes": mismatches,
        "episodes": rows,
    });
    let text = out.to_string();
    println!("{text}");
    if let Some(p) = &a.json_out {
        std::fs::write(p, format!("{text}\n"))
            .map_err(|e| format!("write {}: {e}", p.display()))?;
    }
    Ok(())
}
